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
"""

from __future__ import annotations

import copy
import sys
from bisect import bisect_right, insort
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseStamped
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from pliant_core.deformable.config import Param
from pliant_core.errors import InputError
from pliant_core.needle.ekf import NeedleEKF, reacquire_hint
from pliant_core.needle.task import EKF_PARAMS, entry_pose, make_ekf
from pliant_nodes import conversions as cv
from pliant_nodes.interfaces import publisher, subscription
from pliant_nodes.params import declare_table
from pliant_nodes.runtime import PliantNode, run

NODE_PARAMS: dict[str, Param] = {
    "tracker_rate_hz": Param(40.0, "expected tracker rate (predictions are published when it falls silent), Hz",
                             0.1, 1000.0),
    "input_wait_s": Param(0.5, "joint states silent this long (wall time) → waiting measurements use the last "
                          "known speeds, s", 0.0, 10.0),
    "stale_timeout_s": Param(0.25, "no measurement for this long → no estimate published, diagnostics WARN, s",
                             1e-3, 100.0),
}


class NeedleEkfNode(PliantNode):
    def __init__(self, **node_options: Any) -> None:
        super().__init__("needle_ekf", **node_options)
        self.p = declare_table(self, EKF_PARAMS)
        self.node_p = declare_table(self, NODE_PARAMS)
        self.ekf: NeedleEKF = make_ekf(self.p)
        self.entry = entry_pose(self.p)
        self.rotation: float | None = None  # the stage's rotation (rad) in the newest joint state
        self.t_filter: float | None = None
        self.t_meas: float | None = None
        self.inputs_t: list[float] = []
        self.inputs_u: list[tuple[float, float]] = []
        self.last_joint: tuple[float, tuple[float, float] | None] | None = None  # (stamp, positions)
        self.pending: list[tuple[float, np.ndarray]] = []  # measurements waiting for their inputs, by stamp
        self.late = 0  # measurements filtered without the joint states up to their capture time
        self.joint_wall: float | None = None  # steady time of the last joint state: is that stream alive?
        self.mode = "waiting"
        self.pub_est = publisher(self, "needle_estimate")
        self.pub_state = publisher(self, "needle_ekf_state")
        self.pub_diag = publisher(self, "needle_ekf_diagnostics")
        self.sub_j = subscription(self, "needle_joint_states", self.on_joints)
        self.sub_m = subscription(self, "tracker_pose", self.on_measurement)
        self.timer = self.create_timer(1.0 / float(self.node_p["tracker_rate_hz"]), self.tick)
        self.diag_timer = self.create_timer(0.5, self.publish_diagnostics)
        sigma = f"σ {self.p['measurement_sigma'] * 1e3:g} mm" + (
            f" at the start, adapted in [{self.p['sigma_min'] * 1e3:g}, {self.p['sigma_max'] * 1e3:g}] mm "
            f"(τ {self.p['noise_time_constant_s']:g} s)" if self.p["adaptive_noise"] else " (fixed)")
        self.get_logger().info(f"needle EKF: curvature {self.p['curvature']:g} 1/m, {sigma}, "
                               f"gate χ²(3) p={self.p['gate_probability']}")

    def now_s(self) -> float:
        return float(self.get_clock().now().nanoseconds) * 1e-9

    def on_joints(self, msg: JointState) -> None:
        try:
            u1, u2, pos = cv.parse_needle_state(msg)
        except InputError as exc:
            self.get_logger().warning(f"ignored joint state: {exc}", throttle_duration_sec=2.0)
            return
        u = (u1, u2)
        if self.stamp_refused(msg.header.stamp, "joint state"):
            return
        t = cv.seconds_from_stamp(msg.header.stamp)
        if self.last_joint is not None and t <= self.last_joint[0]:
            if t < self.last_joint[0]:
                self.get_logger().warning(f"ignored joint state stamped {t:.3f} s: older than "
                                          f"{self.last_joint[0]:.3f} s", throttle_duration_sec=2.0)
            return
        last = self.last_joint
        if pos is not None and last is not None and last[1] is not None:
            dt = t - last[0]
            v = (abs(pos[0] - last[1][0]) / dt, abs(pos[1] - last[1][1]) / dt)
            if v[0] > cv.NEEDLE_STATE_SANITY["insertion speed m/s"] or \
                    v[1] > cv.NEEDLE_STATE_SANITY["rotation speed rad/s"]:
                self.get_logger().warning(f"ignored joint state: its positions mean {v[0]:.4g} m/s, {v[1]:.4g} rad/s "
                                          "since the last one, beyond the sanity bounds", throttle_duration_sec=2.0)
                return
        if pos is not None:
            self.rotation = pos[1]
        prev, self.last_joint = self.last_joint, (t, pos)
        if prev is not None and prev[1] is not None and pos is not None:
            # The motion between the two joint states, exactly as the encoders counted it.
            t0, p0 = prev[0], prev[1]
            mean = ((pos[0] - p0[0]) / (t - t0), (pos[1] - p0[1]) / (t - t0))
            if self.inputs_t and self.inputs_t[-1] >= t0:
                self.inputs_u[-1] = mean  # replaces the reported speed that started there
            else:
                self.inputs_t.append(t0)
                self.inputs_u.append(mean)
        self.inputs_t.append(t)  # from t on: the reported speed until the next joint state
        self.inputs_u.append(u)
        if self.t_filter is None:
            self.t_filter = t
        self.joint_wall = self.steady_s()
        if len(self.inputs_t) > 4000:  # keep ~20 s at 200 Hz
            del self.inputs_t[:1000], self.inputs_u[:1000]
        self.drain()

    def _speeds_at(self, t: float) -> tuple[float, float]:
        i = bisect_right(self.inputs_t, t) - 1
        return self.inputs_u[i] if i >= 0 else (0.0, 0.0)

    def _advance(self, ekf: NeedleEKF, t0: float, t1: float) -> None:
        """Predict ``ekf`` from t0 to t1 with the speeds applied in between (piecewise constant)."""
        i = bisect_right(self.inputs_t, t0)
        t = t0
        for tk in self.inputs_t[i:]:
            if tk >= t1:
                break
            ekf.predict(tk - t, *self._speeds_at(t))
            t = tk
        ekf.predict(t1 - t, *self._speeds_at(t))

    def on_measurement(self, msg: PoseStamped) -> None:
        try:
            g = cv.matrix_from_pose(msg.pose)
        except InputError as exc:
            self.get_logger().warning(f"ignored tracker pose: {exc}", throttle_duration_sec=2.0)
            return
        if self.stamp_refused(msg.header.stamp, "tracker pose") or self.frame_refused(msg.header, "tracker_pose",
                                                                                        "tracker pose"):
            return
        t = cv.seconds_from_stamp(msg.header.stamp)
        if self.t_filter is not None and t < self.t_filter:
            self.get_logger().warning("tracker pose older than the filter: ignored", throttle_duration_sec=2.0)
            return
        insort(self.pending, (t, g[:3, 3]), key=lambda m: m[0])
        self.drain()

    def joints_silent(self) -> bool:
        return self.joint_wall is None or self.steady_s() - self.joint_wall > float(self.node_p["input_wait_s"])

    def drain(self, force: bool = False) -> None:
        """Filter the waiting measurements whose inputs have arrived; with ``force`` (the joint
        states have stopped) the rest too. Neither the node clock nor the tracker's later stamps
        are evidence that inputs are missing: rclpy keeps one /clock message, and the executor
        takes one message per topic per turn, so under a backlog both run ahead of queued joint
        states."""
        while self.pending:
            t = self.pending[0][0]
            covered = bool(self.inputs_t) and self.inputs_t[-1] >= t
            if not covered and not force:
                return
            if not covered:
                self.late += 1
                self.get_logger().warning(f"joint states up to {t:.3f} s did not come within input_wait_s: the "
                                          f"last known speeds are used ({self.late} so far)", throttle_duration_sec=2.0)
            self.filter(*self.pending.pop(0))

    def filter(self, t: float, z: np.ndarray) -> None:
        if self.t_filter is None:
            self.t_filter = t
        if t < self.t_filter:
            return
        was_confirmed = self.ekf.confirmed
        try:
            self._advance(self.ekf, self.t_filter, t)
            upd = self.ekf.update(z, reacquire_hint(self.entry, z, self.rotation))
        except InputError as exc:
            self.get_logger().error(f"EKF step failed: {exc}", throttle_duration_sec=2.0)
            return
        self.t_filter = t
        if upd.reinitialized:
            self.get_logger().warning(f"{self.ekf.cfg.reacquire_after} measurements in a row gated out (NIS "
                                      f"{upd.nis:.1f} > {self.ekf.gate:.1f}): filter re-initialised on the "
                                      "measurement; no estimate until it is confirmed")
        elif not upd.accepted:
            self.get_logger().warning(f"measurement gated out (NIS {upd.nis:.1f} > {self.ekf.gate:.1f})",
                                      throttle_duration_sec=2.0)
        if upd.accepted:
            self.t_meas = t
        if not self.ekf.confirmed:
            self.mode = "acquiring"
            return
        if not was_confirmed:
            self.get_logger().info(f"track confirmed ({self.ekf.cfg.confirm_after} measurements in a row agree): "
                                   "publishing estimates")
        self.mode = "tracking"
        if upd.accepted:
            self.publish(self.ekf, t)

    def tick(self) -> None:
        if self.t_filter is None:
            return
        flowing = not self.joints_silent()
        # While joint states flow, "now" is the newest of them: the node clock runs ahead of
        # queued data under a backlog, and a drop-out must be judged — and a prediction made —
        # by the data, with speeds known up to its time.
        now = self.inputs_t[-1] if flowing and self.inputs_t else self.now_s()
        self.drain(force=not flowing)
        if self.t_meas is None or not self.ekf.confirmed:
            # No estimate before a confirmed track: nothing may move on the prior alone.
            if now - self.t_filter > float(self.node_p["stale_timeout_s"]):
                self.mode = "stale"
            return
        since = now - (self.t_meas if self.t_meas is not None else self.t_filter)
        if since < 1.5 / float(self.node_p["tracker_rate_hz"]):
            return
        # Drop-out: publish a prediction; the filter waits for data that may still arrive.
        # Past stale_timeout_s nothing is published: the controller then stops the needle.
        if since > float(self.node_p["stale_timeout_s"]):
            if self.mode != "stale":
                self.get_logger().warning(f"no tracker data for {since:.2f} s: estimates withheld until it returns")
            self.mode = "stale"
            return
        self.mode = "predicting"
        ahead = copy.deepcopy(self.ekf)
        try:
            self._advance(ahead, self.t_filter, now)
        except InputError as exc:
            self.get_logger().error(f"EKF prediction failed: {exc}", throttle_duration_sec=2.0)
            return
        self.publish(ahead, now)

    def publish(self, ekf: NeedleEKF, t: float) -> None:
        h = cv.header(cv.stamp_from_seconds(t), "world")
        g = ekf.g
        self.pub_est.publish(cv.estimate_msg(g, ekf.P, h))
        self.pub_state.publish(Float64MultiArray(data=[float(t)] + [float(v) for v in g[:3, 3]] +
                                                 list(cv.quaternion_from_matrix(g[:3, :3])) +
                                                 [float(v) for v in ekf.P.reshape(-1)]))

    def publish_diagnostics(self) -> None:
        e = self.ekf
        level = DiagnosticStatus.WARN if self.mode == "stale" else DiagnosticStatus.OK
        message = {"stale": "tracker data stale: no estimate published", "predicting": "drop-out: predicting",
                   "tracking": "tracking", "waiting": "waiting for data",
                   "acquiring": "acquiring: measurements do not yet confirm the filter, no estimate published",
                   }[self.mode]
        if self.mode == "acquiring":
            level = DiagnosticStatus.WARN
        values = {"nis": e.last_nis, "accepted": e.accepted, "rejected": e.rejected, "inputs_late": self.late,
                  "reinitialized": e.reinitialized, "sigma_m": e.sigma}
        self.pub_diag.publish(DiagnosticStatus(level=level, name=self.get_fully_qualified_name(), message=message,
                                               values=[KeyValue(key=k, value=repr(float(v)))
                                                       for k, v in values.items()]))
        self.publish_metrics({"ekf_rejected": e.rejected, "ekf_accepted": e.accepted,
                              "ekf_reinitialized": e.reinitialized, "ekf_sigma_m": e.sigma})


def main(args: list[str] | None = None) -> int:
    return run(NeedleEkfNode, args)


if __name__ == "__main__":
    sys.exit(main())
