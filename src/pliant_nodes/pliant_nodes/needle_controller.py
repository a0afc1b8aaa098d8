"""``needle_controller``: steers the needle tip to the target.

From ``needle/estimate`` (the EKF) and ``needle/target`` (it may move during insertion) it
runs :class:`pliant_core.needle.control.NeedleSteering` at ``control_rate_hz`` and publishes
``needle/command`` (insertion and rotation speeds). No target, a NaN target or an estimate
older than ``stale_timeout_s`` → zero speeds and a clear message. The estimate's age is
measured against the newest joint state's stamp (the actuator's time) while joint states
come, else against the node clock: under a backlog rclpy's clock (it keeps one /clock message)
runs ahead of the data still queued, and judged by it a fresh estimate looked stale. The
estimate describes the tip at its capture time; the law acts on it carried forward to the newest
joint state over the stage's motion since (:class:`pliant_core.needle.control.StageHistory`).
It stops when the target is reached (the tip within the braking distance at ``braking_accel``
plus ``command_latency_s`` of travel before the target's plane, so that it comes to rest in
it; plus the travel during the lag of its joint states behind the node clock, when a loaded
process queues them), unreachable (it would need more curvature than the needle has, or lies behind) or the
maximum insertion is reached; once the stage is at rest it reports completion (run_status: OK
when reached) with its estimated final error.
Commands carry the node clock's time when they were computed (not the estimate's capture
time: the estimate may rightly stop during a tracker drop-out while this loop, and its
stale-estimate stop, must go on; a simulator in lockstep waits for this clock).
The loop's latency is measured here, from the stamps: for each estimate, the node clock when
the first command moving the needle on it is computed minus the capture stamp of the tracker
pose behind it (the tracker's own latency, transport, the EKF and this node's wait for its
timer; the command's hop to the actuator is one DDS hop more) — run metrics
``loop_latency_p50_s`` / ``_p99_s`` / ``_max_s``.
"""

from __future__ import annotations

import sys
from collections import deque
from typing import Any

import numpy as np
from geometry_msgs.msg import PointStamped, PoseWithCovarianceStamped
from sensor_msgs.msg import JointState

from pliant_core.errors import InputError
from pliant_core.needle.control import StageHistory, target_problem
from pliant_core.needle.task import CONTROLLER_PARAMS, make_steering
from pliant_core.pacing import LoopLatency
from pliant_nodes import conversions as cv
from pliant_nodes.interfaces import publisher, subscription
from pliant_nodes.params import declare_table
from pliant_nodes.runtime import PliantNode, run

REORDER_S = 1.0  # an estimate this far behind the newest one is refused


class NeedleController(PliantNode):
    def __init__(self, **node_options: Any) -> None:
        super().__init__("needle_controller", **node_options)
        self.p = declare_table(self, CONTROLLER_PARAMS)
        self.steer = make_steering(self.p)
        self.g: np.ndarray | None = None
        self.t_est = 0.0
        self.latency: deque[float] = deque(maxlen=100_000)  # capture → the command answering it, s
        self.t_answered = -1.0  # capture stamp of the estimate the last counted command answered
        self.target: np.ndarray | None = None
        self.insertion: float | None = None
        self.t_joint: float | None = None  # stamp of the newest joint state, s
        self.last_insertion: float | None = None
        self.stage = StageHistory()
        self.speed = 0.0
        self.stopped: tuple[str, str] | None = None
        self.reported = False
        self.armed_at: float | None = None
        self.pub = publisher(self, "needle_command")
        self.sub_e = subscription(self, "needle_estimate", self.on_estimate)
        self.sub_t = subscription(self, "needle_target", self.on_target)
        self.sub_j = subscription(self, "needle_joint_states", self.on_joints)
        self.timer = self.create_timer(1.0 / float(self.p["control_rate_hz"]), self.tick)
        self.get_logger().info(f"needle controller: curvature {self.p['curvature']:g} 1/m (nominal), insertion "
                               f"{self.p['insertion_speed'] * 1e3:g} mm/s; waiting for a target and an estimate")

    def now_s(self) -> float:
        return float(self.get_clock().now().nanoseconds) * 1e-9

    def on_estimate(self, msg: PoseWithCovarianceStamped) -> None:
        if self.stamp_refused(msg.header.stamp, "estimate") or self.frame_refused(msg.header, "needle_estimate",
                                                                                    "estimate"):
            return
        t = cv.seconds_from_stamp(msg.header.stamp)
        if t < self.t_est - REORDER_S:
            # A measurement update may follow a drop-out prediction stamped later (it is the
            # better estimate); one far behind the newest is no estimate of now.
            self.get_logger().warning(f"ignored estimate stamped {t:.3f} s: {self.t_est - t:.3f} s behind the "
                                      f"newest one", throttle_duration_sec=2.0)
            return
        try:
            self.g = cv.matrix_from_pose(msg.pose.pose)
            self.t_est = t
        except InputError as exc:
            self.get_logger().warning(f"ignored estimate: {exc}", throttle_duration_sec=2.0)

    def on_target(self, msg: PointStamped) -> None:
        if self.frame_refused(msg.header, "needle_target", "target"):
            return
        p = np.array([msg.point.x, msg.point.y, msg.point.z], dtype=float)
        problem = target_problem(p)
        if problem is not None:
            self.get_logger().error(f"{problem}: ignored, the needle does not move on it", throttle_duration_sec=2.0)
            return
        self.target = p

    def on_joints(self, msg: JointState) -> None:
        if self.stamp_refused(msg.header.stamp, "joint state"):
            return
        try:
            speed, _, pos = cv.parse_needle_state(msg)
        except InputError as exc:
            self.get_logger().warning(f"ignored joint state: {exc}", throttle_duration_sec=2.0)
            return
        t = cv.seconds_from_stamp(msg.header.stamp)
        if self.t_joint is not None and t <= self.t_joint:
            if t < self.t_joint:  # out of order: the stage's newest state is what the controller acts on
                self.get_logger().warning(f"ignored joint state stamped {t:.3f} s: older than {self.t_joint:.3f} s",
                                          throttle_duration_sec=2.0)
            return
        self.speed = speed
        if t > 0:
            self.t_joint = t
        if pos is not None:
            self.insertion = pos[0]
            self.stage.add(t, *pos)

    def command(self, u1: float, u2: float) -> None:
        self.pub.publish(cv.needle_joints(cv.header(self.get_clock().now().to_msg(), ""), [u1, u2]))

    def tick(self) -> None:
        if self.stopped is not None:
            self.command(0.0, 0.0)
            if not self.reported and abs(self.speed) < 1e-9:
                self.finish()
            return
        if self.target is None or self.g is None:
            self.command(0.0, 0.0)
            return
        if self.armed_at is None:
            self.armed_at = self.now_s()
        if self.now_s() - self.armed_at < float(self.p["start_delay_s"]):
            self.command(0.0, 0.0)
            return
        age = (self.t_joint if self.t_joint is not None else self.now_s()) - self.t_est
        if age > float(self.p["stale_timeout_s"]):
            self.command(0.0, 0.0)
            self.get_logger().warning(f"tip estimate is {age:.2f} s old: needle stopped", throttle_duration_sec=2.0)
            return
        ds = 0.0
        if self.insertion is not None:
            ds = self.insertion - self.last_insertion if self.last_insertion is not None else 0.0
            self.last_insertion = self.insertion
        try:
            g_now = self.stage.propagate(self.g, self.t_est, float(self.p["curvature"]))
            # Joint states queued behind this tick (a loaded process; the node clock keeps only
            # the newest /clock) mean the stage is already further on: stop that much earlier.
            lag = max(0.0, self.now_s() - self.t_joint) if self.t_joint is not None else 0.0
            cmd = self.steer.update(g_now, self.target, ds, lead=abs(self.speed) * min(lag, 1.0))
        except InputError as exc:
            self.command(0.0, 0.0)
            self.get_logger().error(f"no motion: {exc}", throttle_duration_sec=2.0)
            return
        if cmd.stop:
            self.stopped = (cmd.stop, cmd.message)
            self.command(0.0, 0.0)
            log = self.get_logger().info if cmd.stop == "reached" else self.get_logger().error
            log(f"insertion stopped ({cmd.stop}): {cmd.message}")
            return
        self.command(cmd.u1, cmd.u2)
        if self.t_est != self.t_answered:  # the first command acting on this estimate answers it
            self.t_answered = self.t_est
            self.latency.append(max(0.0, self.now_s() - self.t_est))

    def finish(self) -> None:
        assert self.stopped is not None
        self.reported = True
        reason, message = self.stopped
        est = float(np.linalg.norm(self.g[:3, 3] - self.target)) if self.g is not None and self.target is not None \
            else float("nan")
        metrics = {"controller_estimated_error_m": est, "rotation_saturations": self.steer.saturations,
                   "reached": 1.0 if reason == "reached" else 0.0}
        lat = LoopLatency.percentiles(self.latency)
        if lat["n"]:
            metrics.update({"loop_latency_p50_s": lat["p50_s"], "loop_latency_p99_s": lat["p99_s"],
                            "loop_latency_max_s": lat["max_s"]})
        self.publish_metrics({k: v for k, v in metrics.items() if np.isfinite(v)})
        self.report_status(reason == "reached", f"{reason}: {message}")


def main(args: list[str] | None = None) -> int:
    return run(NeedleController, args)


if __name__ == "__main__":
    sys.exit(main())
