"""``needle_ekf``: continuous-discrete EKF of the needle tip.

Inputs: ``needle/joint_states`` (kept as a short history of speeds: with joint positions,
the mean speed over each interval between two joint states — the encoders' exact
increments — else the reported speeds from each stamp on) and ``tracker/pose`` (stamped
with the capture time). A measurement waits until the joint states up to its capture time
have arrived (or the joint states have stopped for ``input_wait_s`` of wall time; then the
last known speeds are used), so the result does not depend on which topic DDS — or this
node's executor, under a backlog — delivered first. Then the filter predicts from its last
time to the capture time with the speeds applied in between, gates and updates
(:class:`pliant_core.needle.ekf.NeedleEKF`), and publishes ``needle/estimate``
(PoseWithCovarianceStamped) and ``needle/ekf_state`` (its stamp in s, the position, the
orientation as a quaternion x, y, z, w and the full covariance of the error in world axes: 44
numbers). Nothing is published until the filter is confirmed: ``confirm_after``
accepted measurements in a row since its start, or since it re-initialised on the
measurements after ``reacquire_after`` rejections in a row (a respawned filter starts at the
entry pose, wherever the needle is: it re-initialises there, with the heading along the chord
from the entry and γ from the stage's rotation, and the controller holds still until it is
confirmed). Only accepted measurements keep the estimate fresh. When the joint
states run 1.5 sample periods past the last measurement (a drop-out) it publishes
predictions at their time instead (the filter itself is not moved past data that may still
arrive); past ``stale_timeout_s`` it withholds estimates (so the controller stops the
needle) and ``needle/ekf_diagnostics`` turns WARN with "tracker data stale". Diagnostics
carry the NIS, the accepted / rejected counts and the poses filtered without their inputs.
The sequencing is :class:`pliant_core.needle.sequencer.EkfSequencer`'s; this node converts,
calls it and publishes what it hands over.
"""

from __future__ import annotations

import sys
from typing import Any

from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseStamped
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from pliant_core.errors import InputError
from pliant_core.needle.task import EKF_PARAMS, SEQUENCER_PARAMS, make_ekf, make_sequencer
from pliant_core.params import Param
from pliant_nodes import conversions as cv
from pliant_nodes.interfaces import publisher, subscription
from pliant_nodes.params import declare_table
from pliant_nodes.runtime import PliantNode, run

NODE_PARAMS: dict[str, Param] = SEQUENCER_PARAMS  # how the filter is fed: the experiment's too
NOTE_THROTTLE_S = 2.0  # a repeating note of one kind is logged at most this often
MODE_MESSAGES = {"stale": "tracker data stale: no estimate published", "predicting": "drop-out: predicting",
                 "tracking": "tracking", "waiting": "waiting for data",
                 "acquiring": "acquiring: measurements do not yet confirm the filter, no estimate published"}


class NeedleEkfNode(PliantNode):
    executor_kind = "events"  # its sim-time periodic work runs from /clock (PliantNode.create_periodic)

    def __init__(self, **node_options: Any) -> None:
        super().__init__("needle_ekf", **node_options)
        self.p = declare_table(self, EKF_PARAMS)
        self.node_p = declare_table(self, NODE_PARAMS)
        self.ekf = make_ekf(self.p)
        self.seq = make_sequencer(self.ekf, self.p, self.node_p,
                                  speed_sanity=(cv.NEEDLE_STATE_SANITY["insertion speed m/s"],
                                                cv.NEEDLE_STATE_SANITY["rotation speed rad/s"]))
        self.noted: dict[str, float] = {}  # note kind → steady time it was last logged
        self.pub_est = publisher(self, "needle_estimate")
        self.pub_state = publisher(self, "needle_ekf_state")
        self.pub_diag = publisher(self, "needle_ekf_diagnostics")
        self.sub_j = subscription(self, "needle_joint_states", self.on_joints)
        self.sub_m = subscription(self, "tracker_pose", self.on_measurement)
        self.timer = self.create_periodic(1.0 / self.node_p.tracker_rate_hz, self.tick)
        self.diag_timer = self.create_periodic(0.5, self.publish_diagnostics)
        sigma = f"σ {self.p.measurement_sigma * 1e3:g} mm" + (
            f" at the start, adapted in [{self.p.sigma_min * 1e3:g}, {self.p.sigma_max * 1e3:g}] mm "
            f"(τ {self.p.noise_time_constant_s:g} s)" if self.p.adaptive_noise else " (fixed)")
        self.get_logger().info(f"needle EKF: curvature {self.p.curvature:g} 1/m, {sigma}, "
                               f"gate χ²(3) p={self.p.gate_probability}")

    def now_s(self) -> float:
        return float(self.get_clock().now().nanoseconds) * 1e-9

    def on_joints(self, msg: JointState) -> None:
        try:
            u1, u2, pos = cv.parse_needle_state(msg)
        except InputError as exc:
            self.get_logger().warning(f"ignored joint state: {exc}", throttle_duration_sec=2.0)
            return
        if self.stamp_refused(msg.header.stamp, "joint state"):
            return
        self.seq.on_joints(cv.seconds_from_stamp(msg.header.stamp), (u1, u2), pos, self.steady_s())
        self.hand_over()

    def on_measurement(self, msg: PoseStamped) -> None:
        try:
            g = cv.matrix_from_pose(msg.pose)
        except InputError as exc:
            self.get_logger().warning(f"ignored tracker pose: {exc}", throttle_duration_sec=2.0)
            return
        if self.stamp_refused(msg.header.stamp, "tracker pose") or self.frame_refused(msg.header, "tracker_pose",
                                                                                        "tracker pose"):
            return
        self.seq.on_measurement(cv.seconds_from_stamp(msg.header.stamp), g[:3, 3])
        self.hand_over()

    def tick(self) -> None:
        self.seq.tick(self.now_s(), self.steady_s())
        self.hand_over()

    def hand_over(self) -> None:
        """Publish the sequencer's estimates and log its notes."""
        estimates, notes = self.seq.take()
        wall = self.steady_s()
        for n in notes:
            # Throttled per kind here: rclpy's own throttle (and severity) is per call site, and
            # one call site serves every note.
            if n.throttle:
                last = self.noted.get(n.kind)
                if last is not None and wall - last < NOTE_THROTTLE_S:
                    continue
                self.noted[n.kind] = wall
            if n.level == "error":
                self.get_logger().error(n.text)
            elif n.level == "warning":
                self.get_logger().warning(n.text)
            else:
                self.get_logger().info(n.text)
        for e in estimates:
            h = cv.header(cv.stamp_from_seconds(e.t), "world")
            self.pub_est.publish(cv.estimate_msg(e.g, e.P, h))
            self.pub_state.publish(Float64MultiArray(data=[float(e.t)] + [float(v) for v in e.g[:3, 3]] +
                                                     list(cv.quaternion_from_matrix(e.g[:3, :3])) +
                                                     [float(v) for v in e.P.reshape(-1)]))

    def publish_diagnostics(self) -> None:
        e, mode = self.ekf, self.seq.mode
        level = DiagnosticStatus.WARN if mode in ("stale", "acquiring") else DiagnosticStatus.OK
        values = {"nis": e.last_nis, "accepted": e.accepted, "rejected": e.rejected, "inputs_late": self.seq.late,
                  "reinitialized": e.reinitialized, "sigma_m": e.sigma}
        self.pub_diag.publish(DiagnosticStatus(level=level, name=self.get_fully_qualified_name(),
                                               message=MODE_MESSAGES[mode],
                                               values=[KeyValue(key=k, value=repr(float(v)))
                                                       for k, v in values.items()]))
        self.publish_metrics({"ekf_rejected": e.rejected, "ekf_accepted": e.accepted,
                              "ekf_reinitialized": e.reinitialized, "ekf_sigma_m": e.sigma})


def main(args: list[str] | None = None) -> int:
    return run(NeedleEkfNode, args)


if __name__ == "__main__":
    sys.exit(main())
