"""Pure message ↔ numpy conversions (no node, no I/O): tested by round trips.

Finger interface: one JointState topic for all fingers. Finger k is the pair of joints
``finger_k/x`` and ``finger_k/y``; ``position`` in m, ``velocity`` in m/s, ``effort`` in N
(on the state topic: the force the finger applies on the object). A command carries either
``position`` (position targets) or ``effort`` (force commands) for any subset of fingers, so
one controller for all fingers and one process per finger use the same topic.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import Point, Point32, PointStamped, Polygon, PolygonStamped, Pose, PoseArray, Quaternion
from numpy.typing import NDArray
from sensor_msgs.msg import JointState
from std_msgs.msg import Header

from pliant_core.errors import InputError

FloatArray = NDArray[np.float64]


def stamp_from_seconds(t: float) -> Time:
    sec = math.floor(t)
    return Time(sec=int(sec), nanosec=min(round((t - sec) * 1e9), 999_999_999))


def seconds_from_stamp(stamp: Time) -> float:
    return float(stamp.sec) + float(stamp.nanosec) * 1e-9


def header(stamp: Time, frame_id: str) -> Header:
    return Header(stamp=stamp, frame_id=frame_id)


def polygon_stamped(points: FloatArray, h: Header) -> PolygonStamped:
    return PolygonStamped(header=h, polygon=Polygon(
        points=[Point32(x=float(x), y=float(y), z=0.0) for x, y in points]))


def points_from_polygon(msg: PolygonStamped) -> FloatArray:
    return np.array([[p.x, p.y] for p in msg.polygon.points], dtype=float).reshape(-1, 2)


def pose_array(points: FloatArray, h: Header) -> PoseArray:
    return PoseArray(header=h, poses=[Pose(position=Point(x=float(x), y=float(y), z=0.0)) for x, y in points])


def points_from_pose_array(msg: PoseArray) -> FloatArray:
    return np.array([[p.position.x, p.position.y] for p in msg.poses], dtype=float).reshape(-1, 2)


def contacts_pose_array(points: FloatArray, directions: FloatArray, h: Header) -> PoseArray:
    """Contact points with their push directions as the yaw of each pose (about z)."""
    poses = []
    for (x, y), (ux, uy) in zip(points, directions, strict=True):
        half = 0.5 * math.atan2(float(uy), float(ux))
        poses.append(Pose(position=Point(x=float(x), y=float(y), z=0.0),
                          orientation=Quaternion(x=0.0, y=0.0, z=math.sin(half), w=math.cos(half))))
    return PoseArray(header=h, poses=poses)


def parse_contacts(msg: PoseArray) -> tuple[FloatArray, FloatArray]:
    """(points (n, 2) m, unit directions (n, 2)); InputError for NaN or a non-planar orientation."""
    pts = points_from_pose_array(msg)
    q = np.array([[p.orientation.x, p.orientation.y, p.orientation.z, p.orientation.w] for p in msg.poses],
                 dtype=float).reshape(-1, 4)
    if not (np.all(np.isfinite(pts)) and np.all(np.isfinite(q))):
        raise InputError("contacts: NaN or infinite values")
    norm = np.linalg.norm(q, axis=1)
    if np.any(np.abs(norm - 1.0) > 1e-3) or np.any(np.abs(q[:, :2]) > 1e-6):
        raise InputError("contacts: each orientation must be a unit rotation about z (push direction as yaw)")
    yaw = 2.0 * np.arctan2(q[:, 2], q[:, 3])
    return pts, np.stack([np.cos(yaw), np.sin(yaw)], axis=1)


def point_from_msg(msg: PointStamped) -> FloatArray:
    """(2,) m; InputError for NaN or infinite values."""
    p = np.array([msg.point.x, msg.point.y], dtype=float)
    if not np.all(np.isfinite(p)):
        raise InputError(f"point: non-finite value {p.tolist()}")
    return p


def point_stamped(p: FloatArray, h: Header) -> PointStamped:
    return PointStamped(header=h, point=Point(x=float(p[0]), y=float(p[1]), z=0.0))



def finger_state(h: Header, positions: FloatArray, velocities: FloatArray, forces: FloatArray,
                 fingers: Sequence[int] | None = None) -> JointState:
    ids = list(range(len(positions))) if fingers is None else list(fingers)
    names = [f"finger_{k}/{axis}" for k in ids for axis in ("x", "y")]
    return JointState(header=h, name=names, position=np.asarray(positions, float).reshape(-1).tolist(),
                      velocity=np.asarray(velocities, float).reshape(-1).tolist(),
                      effort=np.asarray(forces, float).reshape(-1).tolist())


def finger_command(h: Header, fingers: Sequence[int], values: FloatArray, *, mode: str) -> JointState:
    """A command for ``fingers``: mode ``position`` (m) or ``force`` (N)."""
    names = [f"finger_{k}/{axis}" for k in fingers for axis in ("x", "y")]
    flat = np.asarray(values, float).reshape(-1).tolist()
    if mode == "position":
        return JointState(header=h, name=names, position=flat)
    if mode == "force":
        return JointState(header=h, name=names, effort=flat)
    raise ValueError(f"mode must be 'position' or 'force', got {mode!r}")


def parse_finger_joints(msg: JointState, n_fingers: int, field: str | None = None
                        ) -> tuple[list[int], FloatArray, str]:
    """(finger ids, (k, 2) values, mode) of a finger JointState; InputError names the problem.

    ``field`` forces which array is read (``position``, ``velocity`` or ``effort``); by
    default a command must carry exactly one of position or effort.
    """
    names = list(msg.name)
    if field is None:
        has_p, has_e = len(msg.position) > 0, len(msg.effort) > 0
        if has_p == has_e:
            raise InputError("finger command must carry either position (targets, m) or effort (forces, N), "
                             "not both and not neither")
        field = "position" if has_p else "effort"
    values = list(getattr(msg, field))
    if len(values) != len(names):
        raise InputError(f"finger command: {len(names)} names but {len(values)} {field} values")
    per: dict[int, dict[str, float]] = {}
    for name, value in zip(names, values, strict=True):
        finger, _, axis = name.partition("/")
        if not finger.startswith("finger_") or axis not in ("x", "y") or not finger[7:].isdigit():
            raise InputError(f"finger command: bad joint name {name!r} (expected finger_<k>/x or finger_<k>/y)")
        k = int(finger[7:])
        if k >= n_fingers:
            raise InputError(f"finger command: finger {k} does not exist (0..{n_fingers - 1})")
        if axis in per.setdefault(k, {}):
            raise InputError(f"finger command: joint {name!r} given twice")
        per[k][axis] = float(value)
    ids = sorted(per)
    missing = [f"finger_{k}/{a}" for k in ids for a in ("x", "y") if a not in per[k]]
    if missing:
        raise InputError(f"finger command: missing {', '.join(missing)} (both axes are needed)")
    arr = np.array([[per[k]["x"], per[k]["y"]] for k in ids], dtype=float).reshape(-1, 2)
    if not np.all(np.isfinite(arr)):
        raise InputError("finger command: NaN or infinite value")
    return ids, arr, "position" if field == "position" else "force" if field == "effort" else field


def parse_finger_state(msg: JointState, wanted: Sequence[int] | None = None
                       ) -> tuple[FloatArray, FloatArray, FloatArray]:
    """(positions, velocities, forces), each (k, 2), of fingers ``wanted`` (default: all,
    which the message must then list as 0..n-1). InputError names what is wrong."""
    n = len(msg.name) // 2
    ids, pos, _ = parse_finger_joints(msg, n, "position")
    _, vel, _ = parse_finger_joints(msg, n, "velocity")
    _, eff, _ = parse_finger_joints(msg, n, "effort")
    index = {k: i for i, k in enumerate(ids)}
    if wanted is None:
        if ids != list(range(n)):
            raise InputError("finger state must list every finger 0..n-1")
        return pos, vel, eff
    missing = [k for k in wanted if k not in index]
    if missing:
        raise InputError(f"finger state lacks finger(s) {missing}")
    rows = [index[k] for k in wanted]
    return pos[rows], vel[rows], eff[rows]

