"""``shape_planner``: desired contact points and the shape error, from the object state.

Reads the newest ``object/boundary`` and ``fingers/state`` at ``plan_rate_hz`` (node clock —
sim time with use_sim_time) and publishes ``shape/desired_contacts`` (finger k's desired point
is pose k), ``shape/rms_error`` and ``shape/contact_errors``. It accumulates the run's
metrics and, after ``task_duration_s`` of sim time, writes ``shape_trace.npz`` into the
run directory, publishes the metrics and reports the task complete.

Once a second it keeps its state in the run's ``checkpoints/`` (the plan, the metrics so far,
the trace, the task's start time): a respawned planner resumes from there — same plan, same
end time, metrics over the whole run — rather than planning again from the deformed object.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path
from typing import Any

import numpy as np
from geometry_msgs.msg import PolygonStamped
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64, Float64MultiArray

from pliant_core import checkpoint
from pliant_core.deformable.config import SIM_PARAMS
from pliant_core.errors import InputError, PlanningError
from pliant_core.params import Param
from pliant_core.shape.metrics import ShapeMetrics
from pliant_core.shape.task import PLANNER_PARAMS, contact_guard, make_planner, planner_table
from pliant_core.shape.trace import ShapeTrace
from pliant_nodes import conversions as cv
from pliant_nodes.interfaces import publisher, subscription
from pliant_nodes.params import declare_table
from pliant_nodes.runtime import LatestRaw, PliantNode, read_polygon, run

NODE_PARAMS = {
    "metric_prefix": Param("", "prefix of this planner's run metrics (e.g. 'proposed.')"),
    "start_delay_s": Param(0.0, "sim time with the object at rest before the first plan (a recorder started with "
                                "the run holds the initial state), s", 0.0, 3600.0),
}


class ShapePlanner(PliantNode):
    executor_kind = "events"  # its sim-time periodic work runs from /clock (PliantNode.create_periodic)

    def __init__(self, **node_options: Any) -> None:
        super().__init__("shape_planner", **node_options)
        self.p = declare_table(self, PLANNER_PARAMS)
        # A plug-in planner's own parameters (ConfigError for an unknown planner: exit 2, installed ones named).
        self.p = self.p.with_values(declare_table(self, {k: v for k, v in planner_table(self.p).items()
                                                         if k not in self.p}))
        node_p = declare_table(self, NODE_PARAMS)
        self.prefix = node_p.metric_prefix
        self.start_delay = node_p.start_delay_s
        self.first_input_t: float | None = None
        # The object's description (the same parameter file as deformable_sim).
        self.sim_params = declare_table(self, SIM_PARAMS)
        self.planner = make_planner(self.p, self.sim_params)  # ConfigError → exit 2 with the reason
        self.n_expected = len(contact_guard(self.sim_params).rest)  # the object's fingers
        self.boundary: np.ndarray | None = None
        self.contacts: np.ndarray | None = None
        self.n_fingers = 0
        self.desired: np.ndarray | None = None
        self.metrics: ShapeMetrics | None = None
        self.trace: ShapeTrace | None = None
        self.t0: float | None = None
        self.done = False
        self.forces: np.ndarray | None = None
        self.pub_desired = publisher(self, "shape_desired_contacts")
        self.pub_rms = publisher(self, "shape_rms_error")
        self.pub_errors = publisher(self, "shape_contact_errors")
        # Newest sample only, raw, read at the plan rate: the inputs come at 100 Hz and the
        # plan at 10; taking every one as a Python message made this node busier than the
        # simulator (23-30 % of a core in shape_ellipse).
        self.reader = cv.JointStateReader()
        self.boundary_in = LatestRaw(self, read_polygon, "object boundary")
        self.fingers_in = LatestRaw(self, self.reader.read, "finger state")
        self.sub_b = subscription(self, "object_boundary", self.boundary_in.put, raw=True, latest_only=True)
        self.sub_f = subscription(self, "finger_state", self.fingers_in.put, raw=True, latest_only=True)
        self.timer = self.create_periodic(1.0 / self.p.plan_rate_hz, self.tick)
        self.get_logger().info(f"{self.planner.name} planner for {self.planner.curve.description}")
        self.resume()

    def checkpoint_state(self) -> dict[str, Any]:
        assert self.metrics is not None and self.trace is not None and self.t0 is not None
        return {"t0": self.t0, "first_input_t": self.first_input_t if self.first_input_t is not None else self.t0,
                **checkpoint.nest("planner", self.planner.state()),
                **checkpoint.nest("metrics", self.metrics.state()),
                **checkpoint.nest("trace", self.trace.state())}

    def resume(self) -> None:
        """Carry on the run of an earlier process of this node, if it kept a checkpoint."""
        state = self.load_checkpoint()
        if state is None:
            return
        try:
            self.planner.restore(checkpoint.sub(state, "planner"))
            metrics = ShapeMetrics.from_state(checkpoint.sub(state, "metrics"))
            trace = ShapeTrace.from_state(checkpoint.sub(state, "trace"))
            t0, first = float(state["t0"]), float(state["first_input_t"])
        except (KeyError, ValueError, TypeError) as exc:
            self.get_logger().warning(f"starting fresh: checkpoint not usable ({exc})")
            return
        self.metrics, self.trace, self.t0, self.first_input_t = metrics, trace, t0, first
        self.get_logger().info(f"resumed the run from its checkpoint: task started at {t0:.2f} s, "
                               f"{len(metrics.t)} samples, plan kept")

    def take_inputs(self) -> None:
        """Read the newest boundary and finger state that came since the last plan."""
        boundary = self.boundary_in.take()
        if boundary is not None:
            self.on_boundary(boundary)
        state = self.fingers_in.take()
        if state is not None:
            self.on_fingers(state)

    def on_boundary(self, msg: PolygonStamped) -> None:
        pts = cv.points_from_polygon(msg)
        if len(pts) < 3 or not np.all(np.isfinite(pts)):
            self.get_logger().warning(f"ignored object boundary: {len(pts)} points, finite: "
                                      f"{bool(np.all(np.isfinite(pts)))} (needs ≥ 3, all finite)",
                                      throttle_duration_sec=2.0)
            return
        self.boundary = pts

    def on_fingers(self, msg: JointState | cv.RawJointState) -> None:
        try:
            pos, _, force = cv.parse_finger_state(msg)
            if len(pos) != self.n_expected:
                raise InputError(f"{len(pos)} fingers, the object has {self.n_expected}")
            if not (np.all(np.isfinite(pos)) and np.all(np.isfinite(force))):
                raise InputError("positions or forces not finite")
        except InputError as exc:
            self.get_logger().warning(f"ignored finger state: {exc}", throttle_duration_sec=2.0)
            return
        self.n_fingers, self.contacts, self.forces = len(pos), pos, force

    def tick(self) -> None:
        if self.done:
            return
        self.take_inputs()
        if self.contacts is None or self.boundary is None:
            return
        now = self.get_clock().now()
        t = now.nanoseconds * 1e-9
        if self.first_input_t is None:
            self.first_input_t = t
        if t - self.first_input_t < self.start_delay:
            return
        try:
            self.desired = self.planner.plan(self.contacts, self.boundary)
        except PlanningError as exc:
            self.get_logger().error(str(exc))
            self.done = True
            self.report_status(False, str(exc))
            return
        ref = self.planner.reference(self.contacts)
        if self.metrics is None:
            radius = float(np.max(np.linalg.norm(self.boundary - self.boundary.mean(axis=0), axis=1)))
            self.metrics = ShapeMetrics(radius)
            self.trace = ShapeTrace(label=self.prefix.rstrip(".") or "shape",
                                    desired_curve=self.planner.curve.vertices, boundary_initial=self.boundary)
            self.t0 = t
        rms = self.metrics.update(t, self.contacts, ref, self.forces)
        assert self.trace is not None
        self.trace.t.append(t)
        self.trace.rms.append(rms)
        h = cv.header(now.to_msg(), "world")
        self.pub_desired.publish(cv.pose_array(self.desired, h))
        self.pub_rms.publish(Float64(data=rms))
        self.pub_errors.publish(Float64MultiArray(data=self.metrics.errors.tolist()))
        if len(self.metrics.t) % max(1, round(self.p.plan_rate_hz)) == 1:  # about once a second
            self.publish_metrics({f"{self.prefix}rms_error_m": rms})
            self.save_checkpoint(self.checkpoint_state())
        if self.t0 is not None and t - self.t0 >= self.p.task_duration_s:
            self.finish()

    def finish(self) -> None:
        assert self.metrics is not None and self.trace is not None
        self.done = True
        self.trace.boundary_final = self.boundary
        self.trace.contacts_final = self.contacts
        self.trace.desired_contacts = self.planner.reference(self.contacts) if self.contacts is not None else None
        summary = self.metrics.summary()
        self.publish_metrics({f"{self.prefix}{k}": v for k, v in summary.items() if np.isfinite(v)})
        self.save_trace()
        self.get_logger().info(
            f"task complete: RMS shape error {summary['rms_error_final_m'] * 1e3:.3f} mm "
            f"({summary['rms_error_final_rel'] * 100:.2f} % of the radius)")
        self.report_status(True, f"rms_error_final_m={summary['rms_error_final_m']:.3e}")


    def save_trace(self) -> None:
        run_dir = os.environ.get("PLIANT_RUN_DIR")
        trace: ShapeTrace | None = getattr(self, "trace", None)
        if run_dir and trace is not None and trace.t:
            name = f"shape_trace{'_' + self.prefix.rstrip('.') if self.prefix else ''}.npz"
            trace.save(Path(run_dir) / name)

    def destroy_node(self) -> None:
        if not getattr(self, "done", True):  # stopped or failed before the task ended: keep what it saw
            self.trace_partial()
        super().destroy_node()

    def trace_partial(self) -> None:
        trace: ShapeTrace | None = getattr(self, "trace", None)
        if trace is not None:
            trace.boundary_final = self.boundary
            trace.contacts_final = self.contacts
            self.save_trace()


def main(args: list[str] | None = None) -> int:
    return run(ShapePlanner, args)


if __name__ == "__main__":
    sys.exit(main())

