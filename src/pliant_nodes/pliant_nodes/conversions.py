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
from geometry_msgs.msg import (
    Point,
    Point32,
    PointStamped,
    Polygon,
    PolygonStamped,
    Pose,
    PoseArray,
    PoseStamped,
    PoseWithCovarianceStamped,
    Quaternion,
)
from numpy.typing import NDArray
from sensor_msgs.msg import JointState
from std_msgs.msg import Header

from pliant_core.errors import InputError
from pliant_core.needle.kinematics import pose_from_q, rotation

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



# ---------------------------------------------------------------------------- needle
NEEDLE_JOINTS = ("insertion", "rotation")


def needle_joints(h: Header, velocities: Sequence[float], positions: Sequence[float] | None = None) -> JointState:
    """Joints ``insertion`` (m, m/s) and ``rotation`` (rad, rad/s); commands carry velocity only."""
    msg = JointState(header=h, name=list(NEEDLE_JOINTS), velocity=[float(v) for v in velocities])
    if positions is not None:
        msg.position = [float(p) for p in positions]
    return msg


def parse_needle_velocity(msg: JointState) -> tuple[float, float]:
    """(insertion m/s, rotation rad/s); InputError naming what is wrong."""
    names = list(msg.name)
    if sorted(names) != sorted(NEEDLE_JOINTS) or len(msg.velocity) != len(names):
        raise InputError(f"needle joints must be {list(NEEDLE_JOINTS)} with one velocity each, got names {names} "
                         f"and {len(msg.velocity)} velocities")
    v = dict(zip(names, (float(x) for x in msg.velocity), strict=True))
    return v["insertion"], v["rotation"]


def parse_needle_positions(msg: JointState) -> tuple[float, float] | None:
    """(insertion m, rotation rad) when the message carries finite positions, else None."""
    names = list(msg.name)
    if sorted(names) != sorted(NEEDLE_JOINTS) or len(msg.position) != len(names):
        return None
    v = dict(zip(names, (float(x) for x in msg.position), strict=True))
    if not (math.isfinite(v["insertion"]) and math.isfinite(v["rotation"])):
        return None
    return v["insertion"], v["rotation"]


def quaternion_from_matrix(R: FloatArray) -> tuple[float, float, float, float]:
    """(x, y, z, w) of a rotation matrix (Shepperd's method, w ≥ 0)."""
    m = np.asarray(R, dtype=float)
    tr = float(np.trace(m))
    if tr > 0:
        s = 2.0 * math.sqrt(tr + 1.0)
        w, x, y, z = 0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s
    else:
        i = int(np.argmax(np.diag(m)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * math.sqrt(max(1.0 + m[i, i] - m[j, j] - m[k, k], 1e-300))
        q = [0.0, 0.0, 0.0]
        q[i] = 0.25 * s
        q[j] = (m[j, i] + m[i, j]) / s
        q[k] = (m[k, i] + m[i, k]) / s
        w = (m[k, j] - m[j, k]) / s
        x, y, z = q
    if w < 0:
        x, y, z, w = -x, -y, -z, -w
    return float(x), float(y), float(z), float(w)


def matrix_from_quaternion(x: float, y: float, z: float, w: float) -> FloatArray:
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def pose_msg(g: FloatArray) -> Pose:
    x, y, z, w = quaternion_from_matrix(g[:3, :3])
    return Pose(position=Point(x=float(g[0, 3]), y=float(g[1, 3]), z=float(g[2, 3])),
                orientation=Quaternion(x=x, y=y, z=z, w=w))


def pose_stamped(g: FloatArray, h: Header) -> PoseStamped:
    return PoseStamped(header=h, pose=pose_msg(g))


def matrix_from_pose(pose: Pose) -> FloatArray:
    """4 × 4 pose; InputError for NaN or a quaternion that is not unit length."""
    p, o = pose.position, pose.orientation
    vals = np.array([p.x, p.y, p.z, o.x, o.y, o.z, o.w], dtype=float)
    if not np.all(np.isfinite(vals)):
        raise InputError("pose: NaN or infinite values")
    qn = float(np.linalg.norm(vals[3:]))
    if abs(qn - 1.0) > 1e-3:
        raise InputError(f"pose: orientation quaternion has norm {qn:.4g}, must be 1")
    g = np.eye(4)
    g[:3, :3] = matrix_from_quaternion(*(vals[3:] / qn))
    g[:3, 3] = vals[:3]
    return g


def estimate_msg(q: FloatArray, P: FloatArray, h: Header) -> PoseWithCovarianceStamped:
    """The EKF estimate: pose from q, covariance with the angle block mapped to rotations
    about the world axes (ω = e_x α̇ + Rx(α) e_y β̇ + Rx(α) Ry(β) e_z γ̇)."""
    g = pose_from_q(q)
    a, b = float(q[3]), float(q[4])
    J = np.column_stack([[1.0, 0.0, 0.0], rotation(a, 0.0, 0.0)[:, 1], rotation(a, b, 0.0)[:, 2]])
    cov = np.zeros((6, 6))
    cov[:3, :3] = P[:3, :3]
    cov[3:, 3:] = J @ P[3:, 3:] @ J.T
    cov[:3, 3:] = P[:3, 3:] @ J.T
    cov[3:, :3] = cov[:3, 3:].T
    msg = PoseWithCovarianceStamped(header=h)
    msg.pose.pose = pose_msg(g)
    msg.pose.covariance = [float(v) for v in cov.reshape(-1)]
    return msg
