"""A task's trace rebuilt from a bag alone (no ROS): the values the bag holds, None for a
task whose topics it lacks, and the bag plots found through the task registry."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pliant_bag.traces import needle_trace, shape_trace, target_trace
from pliant_bag.types import typestore
from pliant_bag.writer import BagWriter
from pliant_orchestrator.bagplot import plot_bag

STORE = typestore()
T = STORE.types


def cdr(msgtype: str, msg: object) -> bytes:
    return bytes(STORE.serialize_cdr(msg, msgtype))


def header(t: float) -> object:
    return T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=int(t), nanosec=round(t % 1 * 1e9)),
                                    frame_id="world")


def shape_bag(path: Path) -> tuple[list[float], np.ndarray, np.ndarray]:
    """A bag of a shape run: 20 RMS values, a square outline that shrinks, 4 desired contacts."""
    w = BagWriter(path)
    for topic, msgtype in (("/shape/rms_error", "std_msgs/msg/Float64"),
                           ("/object/boundary", "geometry_msgs/msg/PolygonStamped"),
                           ("/shape/desired_contacts", "geometry_msgs/msg/PoseArray")):
        assert w.add(topic, msgtype)
    rms = [0.01 * 0.8 ** k for k in range(20)]
    square = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    for k, value in enumerate(rms):
        t_ns = 1_000_000_000 + 100_000_000 * k
        w.write("/shape/rms_error", t_ns, cdr("std_msgs/msg/Float64", T["std_msgs/msg/Float64"](data=value)))
        outline = square * (1.0 - 0.01 * k)
        poly = T["geometry_msgs/msg/Polygon"](points=[T["geometry_msgs/msg/Point32"](x=x, y=y, z=0.0)
                                                      for x, y in outline])
        w.write("/object/boundary", t_ns, cdr("geometry_msgs/msg/PolygonStamped",
                                              T["geometry_msgs/msg/PolygonStamped"](header=header(t_ns * 1e-9),
                                                                                    polygon=poly)))
    desired = np.array([[0.1, 0.2], [0.3, 0.4], [0.5, 0.6], [0.7, 0.8]])
    poses = [T["geometry_msgs/msg/Pose"](position=T["geometry_msgs/msg/Point"](x=x, y=y, z=0.0),
                                         orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0))
             for x, y in desired]
    w.write("/shape/desired_contacts", 1_000_000_000,
            cdr("geometry_msgs/msg/PoseArray", T["geometry_msgs/msg/PoseArray"](header=header(1.0), poses=poses)))
    w.close()
    return rms, square, desired


def test_a_shape_bag_gives_the_shape_trace_and_no_other(tmp_path: Path) -> None:
    bag = tmp_path / "bag"
    rms, square, desired = shape_bag(bag)
    topics = {"/shape/rms_error", "/object/boundary", "/shape/desired_contacts"}
    tr = shape_trace(bag, topics)
    assert tr is not None
    assert np.allclose(tr.rms, rms) and np.allclose(tr.t, 1.0 + 0.1 * np.arange(20))  # bag time: Float64 has no stamp
    assert np.allclose(tr.boundary_initial, square, atol=1e-7)  # Point32: float32
    assert tr.boundary_final is not None and np.allclose(tr.boundary_final, square * 0.81, atol=1e-6)
    assert np.allclose(tr.desired_curve, desired)
    assert target_trace(bag, topics) is None and needle_trace(bag, topics) is None


def test_bag_plots_come_from_the_tasks_whose_runs_the_bag_holds(tmp_path: Path) -> None:
    bag = tmp_path / "bag"
    shape_bag(bag)
    figures = plot_bag(bag, tmp_path / "figures")
    assert {f.name for f in figures} == {"shapes.png", "rms_error.png"}
    assert all(f.stat().st_size > 1000 for f in figures)
    assert sorted(p.name for p in (tmp_path / "figures").glob("*.npz")) == ["shape_trace.npz"]
