"""``target_planner``: the target-point task — contacts, placement, reference, metrics.

1. Waits for the object (``object/boundary``, ``object/target``), plans the three optimal
   contacts for moving the target from where it is to ``goal`` (push directions = inward
   normals of the measured boundary) and publishes them, latched: ``fingers/placement``
   (where the finger driver — or the simulator — puts its fingers) and ``target/contacts``
   (points and push directions, for the finger controllers).
2. When ``fingers/state`` shows three fingers at the planned points and every finger's
   controller is armed (a first ``target/port``: it holds the plan and a measurement; after
   ``arm_timeout_s`` without, the task fails naming the missing ones) it waits ``settle_s``,
   then publishes the reference ``target/desired`` at ``reference_rate_hz``: a straight line
   from the start to the goal at ``speed`` (before that: the start point).
3. It follows the target, the contact forces (a pull is counted) and every finger's
   ``target/port`` (in ``finger_namespace``); ``task_duration_s`` after the motion began it
   writes ``target_trace.npz`` into the run directory, publishes the run metrics
   (target_error_final_m, time_to_1mm_s, min_observer_energy_j, peak_finger_force_n,
   max_pull_force_n) and reports the task complete.

It keeps its state in the run's ``checkpoints/`` (the plan once made; then, once a second, the
reference line, the metrics and the trace): a respawned planner republishes the same plan and
carries on the same reference — it does not plan again from the displaced object (which had
re-placed the fingers mid-motion and stalled the run).

The sequence and its decisions are :class:`pliant_core.target_point.phases.TargetTask`'s, which
the experiment mode runs too; this node converts, calls it and publishes.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from geometry_msgs.msg import PointStamped, Vector3Stamped
from sensor_msgs.msg import JointState
from std_msgs.msg import Int32MultiArray

from pliant_core.deformable.mesh import inward_normals
from pliant_core.errors import ConfigError, InputError, PlanningError
from pliant_core.target_point.phases import TargetTask
from pliant_core.target_point.task import PLANNER_PARAMS
from pliant_nodes import conversions as cv
from pliant_nodes.interfaces import publisher, subscription
from pliant_nodes.params import declare_table
from pliant_nodes.runtime import LatestRaw, PliantNode, read_polygon, run


class TargetPlanner(PliantNode):
    executor_kind = "events"  # its sim-time periodic work runs from /clock (PliantNode.create_periodic)

    def __init__(self, **node_options: Any) -> None:
        super().__init__("target_planner", **node_options)
        self.p = declare_table(self, PLANNER_PARAMS)
        pattern = self.p.finger_namespace
        if "{k}" not in pattern:
            raise ConfigError(f"finger_namespace must contain {{k}} (finger 0, 1, 2), got {pattern!r}")
        self.task = TargetTask(self.p)
        self.goal = self.task.goal
        self.boundary: np.ndarray | None = None  # the newest read; see latest_boundary()
        self.boundary_in = LatestRaw(self, read_polygon, "object boundary")  # read only when used
        self.reader = cv.JointStateReader()
        self.target: np.ndarray | None = None
        self.ticks = 0
        self.pub_place = publisher(self, "finger_placement")
        self.pub_contacts = publisher(self, "target_contacts")
        self.pub_desired = publisher(self, "target_desired")
        # The boundary (36 points at 100 Hz) is used twice, to plan and at the start: it is kept
        # raw and read then. Every input taken as a Python message, on the SingleThreadedExecutor,
        # had made this node the busiest of the target graph (43 % of a core).
        self.sub_b = subscription(self, "object_boundary", self.boundary_in.put, raw=True, latest_only=True)
        self.sub_t = subscription(self, "object_target", self.on_target)
        self.sub_f = subscription(self, "finger_state", self.on_fingers_raw, raw=True)
        self.sub_ports = [subscription(self, "target_port", self.port_callback(k), namespace=pattern.format(k=k))
                          for k in range(3)]
        self.timer = self.create_periodic(1.0 / self.p.reference_rate_hz, self.tick)
        self.get_logger().info(f"target task: to ({self.goal[0]:.4f}, {self.goal[1]:.4f}) m at "
                               f"{self.p.speed:g} m/s; waiting for the object")
        self.resume()

    @property
    def done(self) -> bool:
        return self.task.done

    # ------------------------------------------------------------------ checkpoint
    def resume(self) -> None:
        """Carry on the task of an earlier process of this node, if it kept a checkpoint."""
        state = self.load_checkpoint()
        if state is None:
            return
        try:
            self.task.restore(state)
        except (KeyError, ValueError, TypeError, ConfigError) as exc:
            self.get_logger().warning(f"starting fresh: checkpoint not usable ({exc})")
            return
        self.publish_plan()
        traj = self.task.traj
        self.get_logger().info("resumed the task from its checkpoint: same plan" + (
            f", motion started at t = {traj.t0:.3f} s" if traj is not None else ", motion not started"))

    def now_s(self) -> float:
        return float(self.get_clock().now().nanoseconds) * 1e-9

    # ------------------------------------------------------------------ inputs
    def latest_boundary(self) -> np.ndarray | None:
        """The newest object boundary: read from its bytes if a newer one came since the last
        call, else the one read then (None before any)."""
        msg = self.boundary_in.take()
        if msg is not None:
            self.boundary = cv.points_from_polygon(msg)
        return self.boundary

    def on_fingers_raw(self, raw: bytes) -> None:
        msg = self.decoded(raw, self.reader.read, "finger state")
        if msg is not None:
            self.on_fingers(msg)

    def on_target(self, msg: PointStamped) -> None:
        checked = self.checked_point(msg, "object_target", "target")
        if checked is None:
            return
        t, self.target = checked
        self.task.observe_target(t, self.target)

    def on_fingers(self, msg: JointState | cv.RawJointState) -> None:
        if self.task.plan is None or self.done:
            return
        try:
            pos, _, force = cv.parse_finger_state(msg)
        except InputError as exc:
            self.get_logger().warning(f"ignored finger state: {exc}", throttle_duration_sec=2.0)
            return
        if self.task.traj is None:
            self.try_start(pos)
            return
        if len(force) == 3:
            self.task.observe_contacts(np.einsum("ij,ij->i", force, self.task.plan.directions))

    def port_callback(self, k: int) -> Callable[[Vector3Stamped], None]:
        return lambda msg: self.on_port(k, msg)

    def on_port(self, k: int, msg: Vector3Stamped) -> None:
        if self.task.arm(k):
            self.get_logger().info(f"finger {k} controller armed ({len(self.task.armed)} of 3)")
        if self.task.metrics is None or self.done:
            return
        e, alpha, f = float(msg.vector.x), float(msg.vector.y), float(msg.vector.z)
        if not np.all(np.isfinite([e, alpha, f])):
            self.get_logger().warning(f"ignored port of finger {k}: non-finite values", throttle_duration_sec=2.0)
            return
        self.task.observe_port(k, cv.seconds_from_stamp(msg.header.stamp), e, alpha, f)

    # ------------------------------------------------------------------ task
    def make_plan(self) -> None:
        boundary = self.latest_boundary()
        assert boundary is not None and self.target is not None
        try:
            plan = self.task.make_plan(boundary, inward_normals(boundary), self.target)
        except (PlanningError, ConfigError) as exc:
            self.fail(f"no contact plan: {exc}")
            return
        self.publish_plan()
        self.get_logger().info(f"contacts at boundary points {list(plan.indices)}, force shares "
                               f"{np.round(plan.shares, 3).tolist()} per N; placing the fingers")
        self.save_checkpoint(self.task.state())

    def publish_plan(self) -> None:
        plan = self.task.plan
        assert plan is not None
        h = cv.header(self.get_clock().now().to_msg(), "world")
        self.pub_place.publish(Int32MultiArray(data=list(plan.indices)))
        self.pub_contacts.publish(cv.contacts_pose_array(plan.points, plan.directions, h))

    def try_start(self, positions: np.ndarray) -> None:
        """Start the reference once the fingers are placed and every finger's controller is
        armed (its port says it holds the plan and a measurement); fail after arm_timeout_s."""
        verdict = self.task.start_check(positions, self.steady_s())
        if verdict == "start":
            self.start_motion()
        elif verdict == "timeout":
            self.fail(f"finger controller(s) {self.task.missing()} never reported the plan and a measurement "
                      f"within {self.task.waited_s(self.steady_s()):.1f} s (no target/port in "
                      f"{self.p.finger_namespace})")

    def start_motion(self) -> None:
        boundary = self.latest_boundary()
        assert self.target is not None and boundary is not None
        t0 = self.task.start(self.now_s(), self.target, boundary)
        traj = self.task.traj
        assert traj is not None
        self.get_logger().info(f"fingers placed; motion starts at t = {t0:.3f} s "
                               f"({traj.duration:.2f} s along the line)")
        self.save_checkpoint(self.task.state())

    def tick(self) -> None:
        if self.done:
            return
        if self.task.plan is None:
            if self.latest_boundary() is not None and self.target is not None:
                self.make_plan()
            return
        if self.task.traj is None:
            return
        t = self.now_s()
        x_d, _ = self.task.reference(t)
        self.pub_desired.publish(cv.point_stamped(x_d, cv.header(self.get_clock().now().to_msg(), "world")))
        self.ticks += 1
        metrics = self.task.metrics
        if metrics is not None and self.ticks % max(1, round(self.p.reference_rate_hz)) == 0:
            self.publish_metrics({"target_error_m": metrics.error})  # about once a second
            self.save_checkpoint(self.task.state())
        if self.task.finished(t):
            self.finish()

    def finish(self) -> None:
        summary = self.task.finish()
        self.publish_metrics({k: v for k, v in summary.items() if np.isfinite(v)})
        self.save_trace()
        self.get_logger().info(
            f"task complete: target error {summary['target_error_final_m'] * 1e3:.3f} mm, within 1 mm after "
            f"{summary['time_to_1mm_s']:.2f} s, least observer energy {summary['min_observer_energy_j']:.3g} J, "
            f"peak push {summary['peak_finger_force_n']:.2f} N, largest pull {summary['max_pull_force_n']:.3g} N")
        self.report_status(True, f"target_error_final_m={summary['target_error_final_m']:.3e}")

    def fail(self, why: str) -> None:
        self.task.done = True
        self.get_logger().error(why)
        self.report_status(False, why)

    def save_trace(self) -> None:
        run_dir = os.environ.get("PLIANT_RUN_DIR")
        task = getattr(self, "task", None)
        trace = task.trace if task is not None else None
        if run_dir and trace is not None and len(trace.t):
            trace.save(Path(run_dir) / "target_trace.npz")

    def destroy_node(self) -> None:
        task = getattr(self, "task", None)
        if task is not None and not task.done:  # stopped or failed before the task ended: keep what it saw
            self.save_trace()
        super().destroy_node()


def main(args: list[str] | None = None) -> int:
    return run(TargetPlanner, args)


if __name__ == "__main__":
    sys.exit(main())
