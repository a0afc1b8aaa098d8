"""``needle_controller``: steers the needle tip to the target.

From ``needle/estimate`` (the EKF) and ``needle/target`` (it may move during insertion) it
runs :class:`pliant_core.needle.control.NeedleSteering` and publishes ``needle/command``
(insertion and rotation speeds): at once on each new estimate, and at ``control_rate_hz`` in
between (the stale-estimate stop and the target's moves go on while no estimate comes). On its
timer alone a 50 Hz loop added up to a period to every estimate: the loop's p99 was 50 ms, 2.5
periods, free-running. No target, a NaN target or an estimate
older than ``stale_timeout_s`` → zero speeds and a clear message. The estimate's age is
measured against the newest joint state's stamp (the actuator's time) while joint states
come, else against the node clock: under a backlog rclpy's clock (it keeps one /clock message)
runs ahead of the data still queued, and judged by it a fresh estimate looked stale. The
estimate describes the tip at its capture time; the law acts on it carried forward to the newest
joint state over the stage's motion since (:class:`pliant_core.needle.control.StageHistory`).
The decisions (waiting, start delay, stale estimate, carrying the estimate forward, the stop
latch) are :class:`pliant_core.needle.supervisor.NeedleSupervisor`'s, which the experiment
mode runs too; this node converts, calls it and publishes. It stops when the target is
reached (the tip within the braking distance at ``braking_accel`` plus ``command_latency_s``
of travel before the target's plane, so that it comes to rest in it; plus the travel during
the lag of its joint states behind the node clock, when a loaded process queues them),
unreachable (it would need more curvature than the needle has, or lies behind) or the
maximum insertion is reached; once the stage is at rest it reports completion (run_status:
OK when reached) with its estimated final error.
Commands carry the node clock's time when they were computed (not the estimate's capture
time: the estimate may rightly stop during a tracker drop-out while this loop, and its
stale-estimate stop, must go on; a simulator in lockstep waits for this clock).
The loop's latency is measured here, from the stamps: for each estimate, the node clock when
the first command moving the needle on it is computed minus the capture stamp of the tracker
pose behind it (the tracker's own latency, transport and the EKF; the command's hop to the
actuator is one DDS hop more) — run metrics
``loop_latency_p50_s`` / ``_p99_s`` / ``_max_s``.
"""

from __future__ import annotations

import sys
from typing import Any

from geometry_msgs.msg import PointStamped, PoseWithCovarianceStamped
from sensor_msgs.msg import JointState

from pliant_core.errors import InputError
from pliant_core.needle.supervisor import NeedleSupervisor
from pliant_core.needle.task import CONTROLLER_PARAMS, make_steering
from pliant_nodes import conversions as cv
from pliant_nodes.interfaces import publisher, subscription
from pliant_nodes.params import declare_table
from pliant_nodes.runtime import PliantNode, run


class NeedleController(PliantNode):
    executor_kind = "events"  # its sim-time periodic work runs from /clock (PliantNode.create_periodic)

    def __init__(self, **node_options: Any) -> None:
        super().__init__("needle_controller", **node_options)
        self.p = declare_table(self, CONTROLLER_PARAMS)
        self.sup = NeedleSupervisor(make_steering(self.p), self.p)
        self.pub = publisher(self, "needle_command")
        self.sub_e = subscription(self, "needle_estimate", self.on_estimate)
        self.sub_t = subscription(self, "needle_target", self.on_target)
        self.sub_j = subscription(self, "needle_joint_states", self.on_joints)
        self.timer = self.create_periodic(1.0 / self.p.control_rate_hz, self.tick)
        self.get_logger().info(f"needle controller: curvature {self.p.curvature:g} 1/m (nominal), insertion "
                               f"{self.p.insertion_speed * 1e3:g} mm/s; waiting for a target and an estimate")

    def now_s(self) -> float:
        return float(self.get_clock().now().nanoseconds) * 1e-9

    def on_estimate(self, msg: PoseWithCovarianceStamped) -> None:
        if self.stamp_refused(msg.header.stamp, "estimate") or self.frame_refused(msg.header, "needle_estimate",
                                                                                    "estimate"):
            return
        try:
            refused = self.sup.on_estimate(cv.seconds_from_stamp(msg.header.stamp), cv.matrix_from_pose(msg.pose.pose))
        except InputError as exc:
            refused = f"ignored estimate: {exc}"
        if refused:
            self.get_logger().warning(refused, throttle_duration_sec=2.0)
            return
        self.tick()  # answer it now

    def on_target(self, msg: PointStamped) -> None:
        if self.frame_refused(msg.header, "needle_target", "target"):
            return
        refused = self.sup.on_target([msg.point.x, msg.point.y, msg.point.z])
        if refused:
            self.get_logger().error(refused, throttle_duration_sec=2.0)

    def on_joints(self, msg: JointState) -> None:
        if self.stamp_refused(msg.header.stamp, "joint state"):
            return
        try:
            speed, _, pos = cv.parse_needle_state(msg)
        except InputError as exc:
            self.get_logger().warning(f"ignored joint state: {exc}", throttle_duration_sec=2.0)
            return
        refused = self.sup.on_joints(cv.seconds_from_stamp(msg.header.stamp), speed, pos)
        if refused:
            self.get_logger().warning(refused, throttle_duration_sec=2.0)

    def tick(self) -> None:
        d = self.sup.tick(self.now_s())
        self.pub.publish(cv.needle_joints(cv.header(self.get_clock().now().to_msg(), ""), [d.u1, d.u2]))
        if d.state == "stale":
            self.get_logger().warning(d.message, throttle_duration_sec=2.0)
        elif d.state == "error":
            self.get_logger().error(d.message, throttle_duration_sec=2.0)
        elif d.state == "stop":
            log = self.get_logger().info if d.stop == "reached" else self.get_logger().error
            log(f"insertion stopped ({d.stop}): {d.message}")
        elif d.report:
            self.publish_metrics(self.sup.metrics())
            self.report_status(d.stop == "reached", f"{d.stop}: {d.message}")


def main(args: list[str] | None = None) -> int:
    return run(NeedleController, args)


if __name__ == "__main__":
    sys.exit(main())
