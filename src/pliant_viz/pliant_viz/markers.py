"""``task_markers`` (package pliant_viz): each task drawn as ``visualization_msgs/MarkerArray``
on ``viz/markers``, for Foxglove's 3-D panel (or RViz).

- ``task: shape`` — the object's outline, the desired curve (``desired_shape``), the desired
  contact points, the fingers and their forces on the object (arrows, ``force_scale`` m/N);
- ``task: target`` — the target point and its path, the ``goal``, the moving reference, the
  contacts and their push directions;
- ``task: needle`` — the true (simulation only), measured and estimated tip, their paths, the
  target and the estimate's ``covariance_sigma``-σ ellipsoid.

Beside the markers, ``viz/task_values`` carries the numbers a live plot wants and no topic
has (``pliant_core.viz.TASK_VALUES``): target point — distance to the goal and to the
reference; needle — estimate and truth to the target, the estimate's error and its NEES.

The geometry is :mod:`pliant_core.viz`; this node only reads the topics and converts. It
publishes at ``rate_hz`` while someone subscribes. A message it cannot read is logged and
skipped: the picture keeps its last good state.
"""

from __future__ import annotations

import sys
from collections import deque
from typing import Any

import numpy as np
from geometry_msgs.msg import Point
from std_msgs.msg import Float64MultiArray, MultiArrayDimension
from visualization_msgs.msg import Marker, MarkerArray

from pliant_core.errors import ConfigError, InputError
from pliant_core.shape.task import desired_curve
from pliant_core.viz import (
    TASK_VALUES,
    Glyph,
    Trail,
    needle_scene,
    needle_values,
    shape_scene,
    target_scene,
    target_values,
)
from pliant_nodes import conversions as cv
from pliant_nodes.interfaces import publisher, subscription
from pliant_nodes.params import declare_table
from pliant_nodes.runtime import PliantNode, run
from pliant_viz.params import MARKER_PARAMS

_KINDS = {"line_strip": Marker.LINE_STRIP, "line_list": Marker.LINE_LIST, "sphere_list": Marker.SPHERE_LIST,
          "sphere": Marker.SPHERE, "arrow": Marker.ARROW}


def marker_msg(g: Glyph, header: Any) -> Marker:
    """One glyph as a Marker (action ADD: it replaces the previous one of its ns and id)."""
    m = Marker(header=header, ns=g.ns, id=g.id, type=_KINDS[g.kind], action=Marker.ADD)
    m.scale.x, m.scale.y, m.scale.z = (float(v) for v in g.scale)
    m.color.r, m.color.g, m.color.b, m.color.a = (float(v) for v in g.rgba)
    p = m.pose
    p.position.x, p.position.y, p.position.z = g.pose[:3]
    p.orientation.x, p.orientation.y, p.orientation.z, p.orientation.w = g.pose[3:]
    m.points = [Point(x=float(x), y=float(y), z=float(z)) for x, y, z in g.points]
    return m


class TaskMarkers(PliantNode):
    def __init__(self, **node_options: Any) -> None:
        super().__init__("task_markers", **node_options)
        p = declare_table(self, MARKER_PARAMS)
        self.task = p.task
        self.force_scale = p.force_scale
        self.sigma = p.covariance_sigma
        goal = [float(v) for v in p["goal"]]
        if len(goal) not in (1, 2):
            raise ConfigError(f"task_markers: goal must be [x, y] m or [0.0] (none), got {goal}")
        self.goal = np.array(goal) if len(goal) == 2 else None
        self.curve = desired_curve(p["desired_shape"]).vertices if p["desired_shape"] else None
        self.trails = {k: Trail(p.trail_points, p.trail_step) for k in
                       ("target", "truth", "measured", "estimate")}
        self.state: dict[str, Any] = {}
        self.bad = 0
        self.pub = publisher(self, "viz_markers")
        self.pub_values = publisher(self, "viz_task_values")
        self.truths: deque[tuple[float, Any]] = deque(maxlen=200)  # (stamp s, 4 × 4 pose): truth for the NEES
        g, last = self.guarded, True  # latest_only: a picture needs the newest state, not a backlog
        if self.task == "shape":
            self.subs = [
                subscription(self, "object_boundary", g("object_boundary", self.on_boundary), latest_only=last),
                subscription(self, "shape_desired_contacts", g("shape_desired_contacts", self.on_desired),
                             latest_only=last),
                subscription(self, "finger_state", g("finger_state", self.on_fingers), latest_only=last)]
        elif self.task == "target":
            self.subs = [
                subscription(self, "object_target", g("object_target", self.on_target)),
                subscription(self, "target_desired", g("target_desired", self.on_reference), latest_only=last),
                subscription(self, "target_contacts", g("target_contacts", self.on_contacts), latest_only=last)]
        else:  # every pose: each one is a point of its path
            self.subs = [
                subscription(self, "needle_tip_truth", g("needle_tip_truth", self.on_tip("truth"))),
                subscription(self, "tracker_pose", g("tracker_pose", self.on_tip("measured"))),
                subscription(self, "needle_estimate", g("needle_estimate", self.on_estimate)),
                subscription(self, "needle_target", g("needle_target", self.on_needle_target), latest_only=last)]
        self.timer = self.create_timer(1.0 / p.rate_hz, self.publish, clock=self.steady)
        self.get_logger().info(f"drawing the {self.task} task on viz/markers")

    def guarded(self, topic_id: str, callback: Any) -> Any:
        def cb(msg: Any) -> None:
            try:
                callback(msg)
            except (InputError, ValueError) as exc:
                self.bad += 1
                self.get_logger().warning(f"{topic_id}: message skipped ({exc})", throttle_duration_sec=2.0)

        return cb

    # shape
    def on_boundary(self, msg: Any) -> None:
        self.state["boundary"] = cv.points_from_polygon(msg)

    def on_desired(self, msg: Any) -> None:
        self.state["desired"] = cv.points_from_pose_array(msg)

    def on_fingers(self, msg: Any) -> None:
        pos, _vel, force = cv.parse_finger_state(msg)
        self.state["fingers"], self.state["forces"] = pos, force

    # target
    def on_target(self, msg: Any) -> None:
        p = cv.point_from_msg(msg)
        self.state["target"] = p
        self.trails["target"].add(p)

    def on_reference(self, msg: Any) -> None:
        self.state["reference"] = cv.point_from_msg(msg)

    def on_contacts(self, msg: Any) -> None:
        self.state["contacts"], self.state["directions"] = cv.parse_contacts(msg)

    # needle
    def on_tip(self, key: str) -> Any:
        def cb(msg: Any) -> None:
            g = cv.matrix_from_pose(msg.pose)
            self.state[key] = g[:3, 3]
            self.trails[key].add(g[:3, 3])
            if key == "truth":
                self.truths.append((cv.seconds_from_stamp(msg.header.stamp), g))

        return cb

    def on_estimate(self, msg: Any) -> None:
        g = cv.matrix_from_pose(msg.pose.pose)
        cov = np.asarray(msg.pose.covariance, dtype=float).reshape(6, 6)
        if not np.all(np.isfinite(cov)):
            raise InputError("estimate covariance: NaN or infinite values")
        self.state["estimate"], self.state["covariance"] = g[:3, 3], cov[:3, :3]
        self.state["estimate_pose"], self.state["covariance6"] = g, cov
        self.state["estimate_t"] = cv.seconds_from_stamp(msg.header.stamp)
        self.trails["estimate"].add(g[:3, 3])

    def truth_at(self, t: float) -> Any:
        """The true pose stamped nearest ``t`` (within 50 ms), for the NEES of an estimate."""
        if not self.truths:
            return None
        stamp, g = min(self.truths, key=lambda sg: abs(sg[0] - t))
        return g if abs(stamp - t) <= 0.05 else None

    def on_needle_target(self, msg: Any) -> None:
        p = msg.point
        self.state["needle_target"] = np.array([p.x, p.y, p.z], dtype=float)

    def scene(self) -> list[Glyph]:
        s = self.state
        if self.task == "shape":
            return shape_scene(s.get("boundary"), self.curve, s.get("desired"), s.get("fingers"), s.get("forces"),
                               force_scale=self.force_scale)
        if self.task == "target":
            return target_scene(s.get("target"), self.trails["target"].points(), self.goal, s.get("reference"),
                                s.get("contacts"), s.get("directions"))
        return needle_scene({k: s.get(k) for k in ("truth", "measured", "estimate")},
                            {k: self.trails[k].points() for k in ("truth", "measured", "estimate")},
                            s.get("needle_target"), s.get("covariance"), sigma=self.sigma)

    def publish(self) -> None:
        self.publish_values()
        if not self.pub.get_subscription_count():
            return
        try:
            glyphs = self.scene()
        except InputError as exc:  # e.g. a covariance that is not positive semi-definite
            self.get_logger().warning(f"nothing drawn: {exc}", throttle_duration_sec=2.0)
            return
        h = cv.header(self.get_clock().now().to_msg(), "world")
        self.pub.publish(MarkerArray(markers=[marker_msg(g, h) for g in glyphs]))

    def values(self) -> list[float]:
        s = self.state
        if self.task == "target":
            return target_values(s.get("target"), self.goal, s.get("reference"))
        if self.task == "needle":
            truth = self.truth_at(s["estimate_t"]) if "estimate_t" in s else None
            return needle_values(truth, s.get("estimate_pose"), s.get("covariance6"), s.get("needle_target"))
        return []

    def publish_values(self) -> None:
        names = TASK_VALUES[self.task]
        if not names or not self.pub_values.get_subscription_count():
            return
        msg = Float64MultiArray(data=[float(v) for v in self.values()])
        msg.layout.dim = [MultiArrayDimension(label=",".join(names), size=len(names), stride=len(names))]
        self.pub_values.publish(msg)


def main(args: list[str] | None = None) -> int:
    return run(TaskMarkers, args)


if __name__ == "__main__":
    sys.exit(main())
