"""The traces a run's nodes leave in its run directory, rebuilt from a bag's topics alone.

Shape (``shape/rms_error``, ``object/boundary``, ``fingers/state``,
``shape/desired_contacts``), target point (``object/target``, ``target/desired``,
``target/contacts``, every ``finger_<k>/target/port``) and needle (``needle/tip_truth``,
``tracker/pose``, ``needle/estimate``, ``needle/target``, ``needle/joint_states``): each
function gives None when the bag lacks its task's topics. ``scripts/pliant bag plot`` draws
them with the run's own report, so a bag gives the same figures as its run.
"""

from __future__ import annotations

import re
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np

from pliant_bag.reader import decode, messages
from pliant_core.needle.task import NeedleTrace
from pliant_core.shape.trace import ShapeTrace
from pliant_core.target_point.task import TargetTrace


def _stamp(msg: Any, ts: int) -> float:
    h = getattr(msg, "header", None)
    if h is not None and (h.stamp.sec or h.stamp.nanosec):
        return float(h.stamp.sec) + float(h.stamp.nanosec) * 1e-9
    return ts * 1e-9


def _load(path: Path, wanted: list[str]) -> dict[str, list[tuple[float, Any]]]:
    out: dict[str, list[tuple[float, Any]]] = defaultdict(list)
    for conn, ts, data in messages(path, wanted):
        msg = decode(conn, data)
        out[conn.topic].append((_stamp(msg, ts), msg))
    return out


def _xy(points: Any) -> np.ndarray:
    return np.array([[p.x, p.y] for p in points], dtype=float).reshape(-1, 2)


def shape_trace(path: Path, topics: set[str]) -> ShapeTrace | None:
    """The shape task's trace: the RMS error over time, the first and last outlines, the desired curve."""
    if "/shape/rms_error" not in topics:
        return None
    d = _load(path, [t for t in ("/shape/rms_error", "/object/boundary", "/fingers/state",
                                 "/shape/desired_contacts") if t in topics])
    b = d.get("/object/boundary", [])
    desired = d.get("/shape/desired_contacts", [])
    tr = ShapeTrace(label="shape (bag)",
                    desired_curve=np.array([[p.position.x, p.position.y] for p in desired[-1][1].poses])
                    if desired else np.zeros((0, 2)),
                    boundary_initial=_xy(b[0][1].polygon.points) if b else np.zeros((0, 2)),
                    t=[t for t, _ in d["/shape/rms_error"]], rms=[float(m.data) for _, m in d["/shape/rms_error"]],
                    boundary_final=_xy(b[-1][1].polygon.points) if b else None)
    return tr


def target_trace(path: Path, topics: set[str]) -> TargetTrace | None:
    """The target-point task's trace: the target over time, the contacts, every finger's passivity port."""
    ports = sorted(t for t in topics if re.fullmatch(r"/finger_(\d+)/target/port", t))
    if "/object/target" not in topics or not ports:
        return None
    d = _load(path, [t for t in ("/object/target", "/target/desired", "/target/contacts", "/object/boundary")
                     if t in topics] + ports)
    contacts = d.get("/target/contacts", [])
    pts = np.array([[p.position.x, p.position.y] for p in contacts[-1][1].poses]) if contacts else np.zeros((3, 2))
    yaw = [2 * np.arctan2(p.orientation.z, p.orientation.w) for p in contacts[-1][1].poses] if contacts else [0] * 3
    target = [(t, np.array([m.point.x, m.point.y])) for t, m in d["/object/target"]]
    desired_pts = [np.array([m.point.x, m.point.y]) for _, m in d.get("/target/desired", [])]
    goal = desired_pts[-1] if desired_pts else target[-1][1]
    first_b = d.get("/object/boundary", [])
    boundary = _xy(first_b[0][1].polygon.points) if first_b else np.zeros((0, 2))
    tt = TargetTrace(label="target (bag)", boundary_initial=boundary, contacts=pts,
                     directions=np.stack([np.cos(yaw), np.sin(yaw)], axis=1), start=target[0][1], goal=goal,
                     t=[t for t, _ in target], target=[x for _, x in target],
                     desired=[desired_pts[min(i, len(desired_pts) - 1)] if desired_pts else x
                              for i, (_, x) in enumerate(target)])
    for topic in ports:
        k = int(topic.split("/")[1].split("_")[1])
        for t, m in d[topic]:
            tt.add_port(k, t, m.vector.x, m.vector.y, m.vector.z)
    return tt


def needle_trace(path: Path, topics: set[str]) -> NeedleTrace | None:
    """The needle task's trace: estimate, truth and depth at each estimate, the measured poses, the target."""
    if not ("/needle/tip_truth" in topics or "/needle/estimate" in topics):
        return None
    d = _load(path, [t for t in ("/needle/tip_truth", "/tracker/pose", "/needle/estimate", "/needle/target",
                                 "/needle/joint_states") if t in topics])
    est = d.get("/needle/estimate", [])
    truth = d.get("/needle/tip_truth", [])
    truth_t = np.array([t for t, _ in truth])
    truth_p = np.array([[m.pose.position.x, m.pose.position.y, m.pose.position.z] for _, m in truth]).reshape(-1, 3)
    joints = d.get("/needle/joint_states", [])
    jt = np.array([t for t, _ in joints])
    tgt = d.get("/needle/target", [])
    goal3 = np.array([tgt[-1][1].point.x, tgt[-1][1].point.y, tgt[-1][1].point.z]) if tgt else np.zeros(3)
    nt = NeedleTrace(label="needle (bag)", target=goal3)
    for t, m in est:
        p = m.pose.pose.position
        nt.t.append(t)
        nt.estimate.append(np.array([p.x, p.y, p.z]))
        if len(truth_t):
            nt.true.append(truth_p[min(int(np.searchsorted(truth_t, t)), len(truth_t) - 1)])
        if len(jt):
            nt.depth.append(float(joints[min(int(np.searchsorted(jt, t)), len(jt) - 1)][1].position[0]))
    nt.measured = [np.array([m.pose.position.x, m.pose.position.y, m.pose.position.z])
                   for _, m in d.get("/tracker/pose", [])]
    return nt
