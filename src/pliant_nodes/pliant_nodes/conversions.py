"""Pure message ↔ numpy conversions (no node, no I/O): tested by round trips.

Finger interface: one JointState topic for all fingers. Finger k is the pair of joints
``finger_k/x`` and ``finger_k/y``; ``position`` in m, ``velocity`` in m/s, ``effort`` in N
(on the state topic: the force the finger applies on the object). A command carries either
``position`` (position targets) or ``effort`` (force commands) for any subset of fingers, so
one controller for all fingers and one process per finger use the same topic.
"""

from __future__ import annotations

import array
import functools
import math
import struct
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, NamedTuple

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
from pliant_core.rotations import matrix_from_quaternion, quaternion_from_matrix

FloatArray = NDArray[np.float64]
POSE_SANITY_M = 10.0  # no tracked pose of this project is this far from its frame's origin: garbage


def stamp_from_seconds(t: float) -> Time:
    sec = math.floor(t)
    return Time(sec=int(sec), nanosec=min(round((t - sec) * 1e9), 999_999_999))


def seconds_from_stamp(stamp: Time | RawStamp) -> float:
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
    if pts.size and float(np.abs(pts).max()) > POSE_SANITY_M:
        raise InputError(f"contacts: a point beyond the {POSE_SANITY_M:g} m sanity bound")
    if float(np.abs(q).max(initial=0.0)) > 2.0:
        raise InputError("contacts: each orientation must be a unit rotation about z (push direction as yaw)")
    norm = np.linalg.norm(q, axis=1)
    if np.any(np.abs(norm - 1.0) > 1e-3) or np.any(np.abs(q[:, :2]) > 1e-6):
        raise InputError("contacts: each orientation must be a unit rotation about z (push direction as yaw)")
    yaw = 2.0 * np.arctan2(q[:, 2], q[:, 3])
    return pts, np.stack([np.cos(yaw), np.sin(yaw)], axis=1)


def point_from_msg(msg: PointStamped) -> FloatArray:
    """(2,) m; InputError for NaN, infinite values or beyond ``POSE_SANITY_M``."""
    point = msg.point
    x, y = point.x, point.y
    if not (abs(x) <= POSE_SANITY_M and abs(y) <= POSE_SANITY_M):  # False for NaN too: one test per message
        if not (math.isfinite(x) and math.isfinite(y)):
            raise InputError(f"point: non-finite value {[x, y]}")
        raise InputError(f"point {[x, y]} m: beyond the {POSE_SANITY_M:g} m sanity bound")
    return np.array((x, y))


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


@functools.lru_cache(maxsize=256)
def finger_layout(names: tuple[str, ...], n_fingers: int) -> tuple[tuple[int, ...], NDArray[np.intp]]:
    """(finger ids in ascending order, (k, 2) index of each finger's x and y value) of a list of
    finger joint names; InputError names the problem. Cached: a topic's messages list the same
    names every time, and parsing them (72 strings for 36 fingers) cost more than the control law
    in a 36-node decentralized graph."""
    per: dict[int, dict[str, int]] = {}
    for i, name in enumerate(names):
        finger, _, axis = name.partition("/")
        if not finger.startswith("finger_") or axis not in ("x", "y") or not finger[7:].isdigit():
            raise InputError(f"finger command: bad joint name {name!r} (expected finger_<k>/x or finger_<k>/y)")
        k = int(finger[7:])
        if k >= n_fingers:
            raise InputError(f"finger command: finger {k} does not exist (0..{n_fingers - 1})")
        if axis in per.setdefault(k, {}):
            raise InputError(f"finger command: joint {name!r} given twice")
        per[k][axis] = i
    ids = tuple(sorted(per))
    missing = [f"finger_{k}/{a}" for k in ids for a in ("x", "y") if a not in per[k]]
    if missing:
        raise InputError(f"finger command: missing {', '.join(missing)} (both axes are needed)")
    index = np.array([[per[k]["x"], per[k]["y"]] for k in ids], dtype=np.intp).reshape(-1, 2)
    index.flags.writeable = False
    return ids, index


# No finger of this project comes near these (m, m/s, N): a value beyond them is garbage (a
# finger state at 1e300 N once became the run's "largest pull").
FINGER_SANITY = {"position": POSE_SANITY_M, "velocity": 100.0, "effort": 1e4}


def _field_values(msg: JointState | RawJointState, field: str, n_names: int, index: NDArray[np.intp]) -> FloatArray:
    seq = getattr(msg, field)
    # A deserialized message holds its doubles in an array.array: read it in place.
    values = np.frombuffer(seq, dtype=float) if isinstance(seq, array.array) and seq.typecode == "d" \
        else np.asarray(seq, dtype=float)
    if len(values) != n_names:
        raise InputError(f"finger command: {n_names} names but {len(values)} {field} values")
    arr = values[index]
    bound = FINGER_SANITY[field]
    largest = float(np.abs(arr).max()) if arr.size else 0.0  # NaN when any value is NaN
    if not largest <= bound:  # one test for both (this runs for every state and command)
        if not np.isfinite(arr).all():
            raise InputError("finger command: NaN or infinite value")
        raise InputError(f"finger {field} {largest:.4g} beyond the sanity bound {bound:g}")
    return arr


class FingerCommandWriter:
    """Serialized finger commands (CDR, as the middleware sends them) for a fixed set of
    fingers, mode and frame: the names are serialized once, each command only writes its stamp
    and values into a copy, and is published raw (``Publisher.publish`` takes bytes).

    Building a JointState and having rclpy convert and serialize it cost ~140 us per command
    on a 2 GHz core, this ~10 us: a 36-node decentralized graph sends 3,600 commands/s. The
    byte offsets of stamp and values are found in a template serialized by the middleware's
    own type support (with marker values), not assumed from the CDR rules.
    """

    _SEC, _NSEC = 0x1A2B3C4D, 0x0A1B2C3D

    def __init__(self, fingers: Sequence[int], mode: str, frame_id: str) -> None:
        n = 2 * len(fingers)
        if n == 0:
            raise ValueError("FingerCommandWriter needs at least one finger")
        markers = [float.fromhex(f"0x1.{i + 1:03x}5a5a5a5a5p-1011") for i in range(n)]
        msg = finger_command(header(Time(sec=self._SEC, nanosec=self._NSEC), frame_id), fingers,
                             np.array(markers).reshape(-1, 2), mode=mode)
        raw = serialized_exactly(msg)
        order = "<" if raw[1] == 1 else ">"  # CDR encapsulation: 0x0001 little, 0x0000 big endian
        self._stamp_fmt, self._values_fmt = f"{order}iI", f"{order}{n}d"
        self._stamp_at = _find_once(raw, struct.pack(self._stamp_fmt, self._SEC, self._NSEC), "stamp")
        self._values_at = _find_once(raw, struct.pack(self._values_fmt, *markers), "values")
        self._buf = bytearray(raw)
        self.n_values = n

    def serialize(self, stamp: Time | RawStamp, values: FloatArray) -> bytes:
        """The command stamped ``stamp`` with (k, 2) ``values`` (m or N), serialized."""
        flat = np.asarray(values, dtype=float).reshape(-1).tolist()
        if len(flat) != self.n_values:
            raise ValueError(f"FingerCommandWriter: {self.n_values} values expected, got {len(flat)}")
        struct.pack_into(self._stamp_fmt, self._buf, self._stamp_at, stamp.sec, stamp.nanosec)
        struct.pack_into(self._values_fmt, self._buf, self._values_at, *flat)
        return bytes(self._buf)


class FingerStateWriter:
    """Serialized finger states (``fingers/state``: position, velocity and effort of every
    finger) for a fixed set of fingers and frame, as :class:`FingerCommandWriter` writes
    commands: the names are serialized once, each state writes its stamp and its three arrays
    into the template. Building the 72-joint JointState and having rclpy convert it took
    ~390 us per state on a 2 GHz core, at the simulator's 100 Hz."""

    _SEC, _NSEC = 0x1A2B3C4D, 0x0A1B2C3D

    def __init__(self, fingers: Sequence[int], frame_id: str) -> None:
        n = 2 * len(fingers)
        if n == 0:
            raise ValueError("FingerStateWriter needs at least one finger")
        marks = [[float.fromhex(f"0x1.{j + 1:01x}{i + 1:03x}5a5a5a5p-1011") for i in range(n)] for j in range(3)]
        pos, vel, eff = (np.array(m).reshape(-1, 2) for m in marks)
        msg = finger_state(header(Time(sec=self._SEC, nanosec=self._NSEC), frame_id), pos, vel, eff,
                           fingers=list(fingers))
        raw = serialized_exactly(msg)
        order = "<" if raw[1] == 1 else ">"
        self._stamp_fmt = f"{order}iI"
        self._stamp_at = _find_once(raw, struct.pack(self._stamp_fmt, self._SEC, self._NSEC), "stamp")
        self._buf = bytearray(raw)
        self._arrays = [np.frombuffer(self._buf, dtype=np.dtype(f"{order}f8"), count=n,
                                      offset=_find_once(raw, struct.pack(f"{order}{n}d", *m), "values"))
                        for m in marks]
        self.n_values = n

    def serialize(self, stamp: Time | RawStamp, positions: FloatArray, velocities: FloatArray,
                  forces: FloatArray) -> bytes:
        """The state stamped ``stamp`` with (k, 2) positions (m), velocities (m/s) and forces (N)."""
        for arr, values in zip(self._arrays, (positions, velocities, forces), strict=True):
            flat = np.asarray(values, dtype=float).reshape(-1)
            if flat.size != self.n_values:
                raise ValueError(f"FingerStateWriter: {self.n_values} values expected, got {flat.size}")
            arr[:] = flat
        struct.pack_into(self._stamp_fmt, self._buf, self._stamp_at, stamp.sec, stamp.nanosec)
        return bytes(self._buf)


class PolygonWriter:
    """Serialized ``PolygonStamped`` messages of a fixed number of points and frame (the
    simulator's ``object/boundary``), written into a template as :class:`FingerStateWriter`
    writes states: building 36 Point32 objects and having rclpy convert them took ~680 us per
    message on a 2 GHz core, at 100 Hz. Points are float32 on the wire, z = 0."""

    _SEC, _NSEC = 0x1A2B3C4D, 0x0A1B2C3D

    def __init__(self, n_points: int, frame_id: str) -> None:
        if n_points < 1:
            raise ValueError("PolygonWriter needs at least one point")
        marks = np.array([[1000.25 + 2 * i, 1001.25 + 2 * i, -1.5 - i] for i in range(n_points)], dtype=np.float32)
        msg = PolygonStamped(header=header(Time(sec=self._SEC, nanosec=self._NSEC), frame_id), polygon=Polygon(
            points=[Point32(x=float(x), y=float(y), z=float(z)) for x, y, z in marks]))
        raw = serialized_exactly(msg)
        order = "<" if raw[1] == 1 else ">"
        self._stamp_fmt = f"{order}iI"
        self._stamp_at = _find_once(raw, struct.pack(self._stamp_fmt, self._SEC, self._NSEC), "stamp")
        at = _find_once(raw, marks.astype(f"{order}f4").tobytes(), "points")
        self._buf = bytearray(raw)
        self._points = np.frombuffer(self._buf, dtype=np.dtype(f"{order}f4"), count=3 * n_points,
                                     offset=at).reshape(n_points, 3)
        self._points[:, 2] = 0.0
        self.n_points = n_points

    def serialize(self, stamp: Time | RawStamp, points: FloatArray) -> bytes:
        """The polygon stamped ``stamp`` through (n, 2) ``points`` (m)."""
        pts = np.asarray(points, dtype=float)
        if pts.shape != (self.n_points, 2):
            raise ValueError(f"PolygonWriter: ({self.n_points}, 2) points expected, got {pts.shape}")
        self._points[:, :2] = pts
        struct.pack_into(self._stamp_fmt, self._buf, self._stamp_at, stamp.sec, stamp.nanosec)
        return bytes(self._buf)


def serialized_exactly(msg: Any, max_cut: int = 64) -> bytes:
    """``msg`` serialized by the middleware's type support, cut to the bytes its fields take:
    the template of a writer above. rclpy's ``serialize_message`` returns the buffer the type
    support sized for the message, and that size counts alignment for empty sequences of
    8-byte values that the serializer then does not write: a finger command (velocity and
    effort empty) came out 8 bytes longer than the same message published by rclpy, with junk
    in them, and rosbags rejects such a message ("CDR message size mismatch"), so a recorded
    run's commands could not be exported. The length kept is that of the shortest prefix
    that still deserializes to an equal message (a shorter one fails to deserialize)."""
    from rclpy.serialization import deserialize_message, serialize_message

    raw = serialize_message(msg)
    n = len(raw)
    while n > max(4, len(raw) - max_cut):
        try:
            if deserialize_message(raw[:n - 1], type(msg)) != msg:
                break
        except Exception:  # the type support's error on too few bytes: n is the exact length
            break
        n -= 1
    return raw[:n]


def _find_once(raw: bytes, pattern: bytes, what: str) -> int:
    at = raw.find(pattern)
    if at < 0 or raw.find(pattern, at + 1) >= 0:
        raise RuntimeError(f"finger message writer: the {what} marker is not found exactly once in the template")
    return at


# Named tuples, not dataclasses: a simulator reads thousands of these a second, and a tuple is
# built in half the time.
class RawStamp(NamedTuple):
    sec: int
    nanosec: int


class RawHeader(NamedTuple):
    stamp: RawStamp
    frame_id: str


class RawJointState(NamedTuple):
    """A JointState read from its serialized bytes by :class:`JointStateReader`: the fields the
    parsers here use, the arrays as read-only views of the bytes."""

    header: RawHeader
    name: tuple[str, ...]
    position: FloatArray
    velocity: FloatArray
    effort: FloatArray


@dataclass
class _JointLayout:
    prefix: bytes               # the serialized frame id and names (from byte 12 on)
    frame_id: str
    names: tuple[str, ...]
    counts: tuple[tuple[int, int, int], ...]  # (offset of the count, count, offset of the doubles) per array


# Byte order ("<" or ">", from the CDR encapsulation) → the reader's fixed-size fields.
_STAMP = {e: struct.Struct(f"{e}iI") for e in "<>"}
_U32 = {e: struct.Struct(f"{e}I") for e in "<>"}
_F8 = {e: np.dtype(f"{e}f8") for e in "<>"}


class JointStateReader:
    """Reads serialized ``sensor_msgs/JointState`` (plain CDR, as Fast DDS and rmw_zenoh send
    ROS 2 messages) without building the Python message, which rclpy takes ~80 us for a
    2-joint command and several times that for a 72-joint finger state on a 2 GHz core — the
    simulator of a 36-node decentralized graph takes 3,600 commands/s.

    The frame id and names of a layout are decoded once; later messages with the same bytes
    there only have their stamp and array counts read, and the arrays are numpy views. The first
    message of every new layout is also deserialized by the middleware's type support and
    compared field by field: on any difference (or another encapsulation) the reader
    switches itself off for good and every message is deserialized the usual way (``fallbacks``).
    """

    MAX_LAYOUTS = 512

    def __init__(self) -> None:
        # message length → prefix length → prefix bytes → layout: one slice and one lookup
        # per message, however many layouts (a simulator hears one per finger node).
        self._layouts: dict[int, dict[int, dict[bytes, _JointLayout]]] = {}
        self._n_layouts = 0
        self.enabled = True
        self.fallbacks = 0

    def read(self, raw: bytes) -> RawJointState | JointState:
        if self.enabled:
            try:
                return self._read(raw)
            except (struct.error, ValueError, IndexError, UnicodeDecodeError):
                pass  # malformed for this reader: the type support decides below
        self.fallbacks += 1
        from rclpy.serialization import deserialize_message

        return deserialize_message(raw, JointState)

    def _read(self, raw: bytes) -> RawJointState:
        if len(raw) < 16 or raw[0] != 0 or raw[1] not in (0, 1):
            raise ValueError("not plain CDR")
        e = "<" if raw[1] == 1 else ">"
        sec, nanosec = _STAMP[e].unpack_from(raw, 4)
        by_size = self._layouts.get(len(raw))
        if by_size is not None:
            u32 = _U32[e].unpack_from
            for size, by_prefix in by_size.items():
                lay = by_prefix.get(raw[12:12 + size])
                if lay is None:
                    continue
                (p_at, p_n, _), (v_at, v_n, _), (f_at, f_n, _) = lay.counts
                if u32(raw, p_at)[0] == p_n and u32(raw, v_at)[0] == v_n and u32(raw, f_at)[0] == f_n:
                    return self._view(raw, e, sec, nanosec, lay)
        lay = self._parse_layout(raw, e)
        msg = self._view(raw, e, sec, nanosec, lay)
        self._verify(raw, msg)
        if self._n_layouts < self.MAX_LAYOUTS:
            self._layouts.setdefault(len(raw), {}).setdefault(len(lay.prefix), {})[lay.prefix] = lay
            self._n_layouts += 1
        return msg

    @staticmethod
    def _parse_layout(raw: bytes, e: str) -> _JointLayout:
        def u32(at: int) -> int:
            return int(struct.unpack_from(f"{e}I", raw, at)[0])

        def text(at: int) -> tuple[str, int]:
            n = u32(at)
            if n < 1 or at + 4 + n > len(raw) or raw[at + 4 + n - 1] != 0:
                raise ValueError("bad string")
            return raw[at + 4:at + 4 + n - 1].decode("utf-8"), at + 4 + n

        def align(at: int, k: int) -> int:  # CDR aligns from the end of the 4-byte encapsulation
            return at + (-(at - 4)) % k

        frame_id, at = text(12)
        at = align(at, 4)
        n_names, at = u32(at), at + 4
        names = []
        for _ in range(n_names):
            name, at = text(align(at, 4))
            names.append(name)
        prefix_end = at
        counts = []
        for _ in range(3):  # position, velocity, effort
            at = align(at, 4)
            n, count_at = u32(at), at
            at += 4
            if n:
                at = align(at, 8)
            counts.append((count_at, n, at))
            at += 8 * n
        if at > len(raw):
            raise ValueError("arrays run past the end")
        return _JointLayout(raw[12:prefix_end], frame_id, tuple(names), tuple(counts))

    @staticmethod
    def _view(raw: bytes, e: str, sec: int, nanosec: int, lay: _JointLayout) -> RawJointState:
        f8 = _F8[e]
        (_, p_n, p_off), (_, v_n, v_off), (_, f_n, f_off) = lay.counts
        return RawJointState(RawHeader(RawStamp(sec, nanosec), lay.frame_id), lay.names,
                             np.frombuffer(raw, dtype=f8, count=p_n, offset=p_off),
                             np.frombuffer(raw, dtype=f8, count=v_n, offset=v_off),
                             np.frombuffer(raw, dtype=f8, count=f_n, offset=f_off))

    def _verify(self, raw: bytes, got: RawJointState) -> None:
        from rclpy.serialization import deserialize_message

        ref = deserialize_message(raw, JointState)
        same = (ref.header.stamp.sec == got.header.stamp.sec and ref.header.stamp.nanosec == got.header.stamp.nanosec
                and ref.header.frame_id == got.header.frame_id and tuple(ref.name) == got.name
                and all(np.asarray(getattr(ref, f), dtype=float).astype("<f8").tobytes()
                        == getattr(got, f).astype("<f8").tobytes() for f in ("position", "velocity", "effort")))
        if not same:
            self.enabled = False
            raise ValueError("this reader disagrees with the type support: switched off")


class PosePointsReader:
    """The positions (x, y) of a serialized ``geometry_msgs/PoseArray``, read from its bytes.

    rclpy's deserialization builds a Pose, a Point and a Quaternion object per pose: for the
    36-point desired contacts that 36 controller nodes each read, that was a sixth of their
    containers' time. A PoseArray's CDR is a header, a count and 7 float64 per pose, so the
    positions are one strided view. The first message of each (frame, count) layout is also
    deserialized by the type support and compared; on any difference (or a malformed message)
    the reader switches itself off for good and deserializes every message (``fallbacks``).
    """

    MAX_CHECKED = 64

    def __init__(self) -> None:
        self.enabled = True
        self.fallbacks = 0
        self._checked: set[tuple[int, bytes]] = set()

    def read(self, raw: bytes) -> tuple[str, FloatArray]:
        """(frame_id, (n, 2) positions in m) of the PoseArray in ``raw``."""
        if self.enabled:
            try:
                return self._read(raw)
            except (struct.error, ValueError, UnicodeDecodeError):
                pass  # malformed for this reader: the type support decides below
        self.fallbacks += 1
        from rclpy.serialization import deserialize_message

        msg = deserialize_message(raw, PoseArray)
        return msg.header.frame_id, points_from_pose_array(msg)

    def _read(self, raw: bytes) -> tuple[str, FloatArray]:
        if len(raw) < 20 or raw[0] != 0 or raw[1] not in (0, 1):
            raise ValueError("not plain CDR")
        e = "<" if raw[1] == 1 else ">"
        n_frame = struct.unpack_from(f"{e}I", raw, 12)[0]
        end = 16 + n_frame
        if n_frame < 1 or end > len(raw) or raw[end - 1] != 0:
            raise ValueError("bad frame_id")
        at = end + (-(end - 4)) % 4  # CDR aligns from the end of the 4-byte encapsulation
        n = struct.unpack_from(f"{e}I", raw, at)[0]
        at += 4
        if n:
            at += (-(at - 4)) % 8
        if at + 56 * n != len(raw):
            raise ValueError("the poses do not fill the message")
        frame = raw[16:end - 1]
        values = np.frombuffer(raw, dtype=np.dtype(f"{e}f8"), count=7 * n, offset=at).reshape(n, 7)
        pts = np.array(values[:, :2], dtype=float)
        key = (n, frame)
        if key not in self._checked:
            self._verify(raw, pts)
            if len(self._checked) < self.MAX_CHECKED:
                self._checked.add(key)
        return frame.decode("utf-8"), pts

    def _verify(self, raw: bytes, pts: FloatArray) -> None:
        from rclpy.serialization import deserialize_message

        ref = points_from_pose_array(deserialize_message(raw, PoseArray))
        if ref.shape != pts.shape or ref.astype("<f8").tobytes() != pts.astype("<f8").tobytes():
            self.enabled = False
            raise ValueError("this reader disagrees with the type support: switched off")


def parse_finger_joints(msg: JointState | RawJointState, n_fingers: int, field: str | None = None
                        ) -> tuple[list[int], FloatArray, str]:
    """(finger ids, (k, 2) values, mode) of a finger JointState; InputError names the problem.

    ``field`` forces which array is read (``position``, ``velocity`` or ``effort``); by
    default a command must carry exactly one of position or effort.
    """
    names = tuple(msg.name)
    if field is None:
        has_p, has_e = len(msg.position) > 0, len(msg.effort) > 0
        if has_p == has_e:
            raise InputError("finger command must carry either position (targets, m) or effort (forces, N), "
                             "not both and not neither")
        field = "position" if has_p else "effort"
    ids, index = finger_layout(names, n_fingers)  # (the value count is _field_values' to check)
    arr = _field_values(msg, field, len(names), index)
    return list(ids), arr, "position" if field == "position" else "force" if field == "effort" else field


def parse_finger_state(msg: JointState | RawJointState, wanted: Sequence[int] | None = None
                       ) -> tuple[FloatArray, FloatArray, FloatArray]:
    """(positions, velocities, forces), each (k, 2), of fingers ``wanted`` (default: all,
    which the message must then list as 0..n-1); only the wanted fingers' values are read (a
    NaN of another finger is not this reader's concern). InputError names what is wrong."""
    names = tuple(msg.name)
    index = _state_index(names, None if wanted is None else tuple(wanted))
    return (_field_values(msg, "position", len(names), index), _field_values(msg, "velocity", len(names), index),
            _field_values(msg, "effort", len(names), index))


def parse_finger_motion(msg: JointState | RawJointState, wanted: Sequence[int]) -> tuple[FloatArray, FloatArray]:
    """(positions, velocities), each (k, 2), of fingers ``wanted``: :func:`parse_finger_state`
    without the forces, which a finger's control law does not use."""
    names = tuple(msg.name)
    index = _state_index(names, tuple(wanted))
    return _field_values(msg, "position", len(names), index), _field_values(msg, "velocity", len(names), index)


@functools.lru_cache(maxsize=256)
def _state_index(names: tuple[str, ...], wanted: tuple[int, ...] | None) -> NDArray[np.intp]:
    ids, index = finger_layout(names, len(names) // 2)
    if wanted is None:
        if ids != tuple(range(len(names) // 2)):
            raise InputError("finger state must list every finger 0..n-1")
        return index
    row = {k: i for i, k in enumerate(ids)}
    missing = [k for k in wanted if k not in row]
    if missing:
        raise InputError(f"finger state lacks finger(s) {missing}")
    out = index[[row[k] for k in wanted]]
    out.flags.writeable = False
    return out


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


# No needle stage of this project comes near these: a joint state beyond them is garbage.
NEEDLE_STATE_SANITY = {"insertion m": 10.0, "rotation rad": 1e7, "insertion speed m/s": 10.0,
                       "rotation speed rad/s": 1e4}


def parse_needle_positions(msg: JointState) -> tuple[float, float] | None:
    """(insertion m, rotation rad) when the message carries positions, else None; InputError
    when they are not finite or beyond ``NEEDLE_STATE_SANITY``."""
    names = list(msg.name)
    if sorted(names) != sorted(NEEDLE_JOINTS) or len(msg.position) != len(names):
        return None
    v = dict(zip(names, (float(x) for x in msg.position), strict=True))
    _sane(v["insertion"], "insertion m")
    _sane(v["rotation"], "rotation rad")
    return v["insertion"], v["rotation"]


def _sane(value: float, what: str) -> None:
    bound = NEEDLE_STATE_SANITY[what]
    if not (math.isfinite(value) and abs(value) <= bound):
        raise InputError(f"needle joint state: {what.rsplit(' ', 1)[0]} {value!r} {what.rsplit(' ', 1)[1]} is not "
                         f"finite or beyond the sanity bound {bound:g}")


def parse_needle_state(msg: JointState) -> tuple[float, float, tuple[float, float] | None]:
    """A measured needle joint state: (insertion speed m/s, rotation speed rad/s, positions or
    None); InputError for wrong joints or any value not finite or beyond the sanity bounds."""
    u1, u2 = parse_needle_velocity(msg)
    _sane(u1, "insertion speed m/s")
    _sane(u2, "rotation speed rad/s")
    return u1, u2, parse_needle_positions(msg)


def pose_msg(g: FloatArray) -> Pose:
    x, y, z, w = quaternion_from_matrix(g[:3, :3])
    return Pose(position=Point(x=float(g[0, 3]), y=float(g[1, 3]), z=float(g[2, 3])),
                orientation=Quaternion(x=x, y=y, z=z, w=w))


def pose_stamped(g: FloatArray, h: Header) -> PoseStamped:
    return PoseStamped(header=h, pose=pose_msg(g))


def matrix_from_pose(pose: Pose) -> FloatArray:
    """4 × 4 pose; InputError for NaN, a position beyond ``POSE_SANITY_M`` or a quaternion that is
    not unit length."""
    p, o = pose.position, pose.orientation
    return pose_from_values(np.array([p.x, p.y, p.z, o.x, o.y, o.z, o.w], dtype=float))


def pose_from_values(vals: FloatArray) -> FloatArray:
    """4 × 4 pose of (x, y, z, qx, qy, qz, qw), with the checks of :func:`matrix_from_pose`."""
    vals = np.asarray(vals, dtype=float).reshape(-1)
    if vals.shape != (7,):
        raise InputError(f"pose: 7 values (position, quaternion x y z w), got {vals.shape[0]}")
    if not np.all(np.isfinite(vals)):
        raise InputError("pose: NaN or infinite values")
    dist = float(np.max(np.abs(vals[:3])))  # (no overflow for 1e300, as the norm would)
    dist = dist if dist > POSE_SANITY_M else float(np.linalg.norm(vals[:3]))
    if dist > POSE_SANITY_M:
        raise InputError(f"pose: position {dist:.4g} m from the origin, beyond the {POSE_SANITY_M:g} m sanity bound")
    qn = float(np.abs(vals[3:]).max())  # (no overflow for 1e300)
    qn = qn if qn > 2.0 else float(np.linalg.norm(vals[3:]))
    if abs(qn - 1.0) > 1e-3:
        raise InputError(f"pose: orientation quaternion has norm {qn:.4g}, must be 1")
    g = np.eye(4)
    g[:3, :3] = matrix_from_quaternion(*(vals[3:] / qn))
    g[:3, 3] = vals[:3]
    return g


def estimate_msg(g: FloatArray, P: FloatArray, h: Header) -> PoseWithCovarianceStamped:
    """The EKF estimate: pose ``g`` and the covariance of its error — position, then rotations
    about the world axes, as PoseWithCovariance has it and as the filter keeps it."""
    msg = PoseWithCovarianceStamped(header=h)
    msg.pose.pose = pose_msg(g)
    msg.pose.covariance = [float(v) for v in np.asarray(P, dtype=float).reshape(-1)]
    return msg


def to_plain(msg: object) -> object:
    """A message as plain data — dicts of fields, lists, floats, ints, strings — for tools
    that handle any type (the fuzzer); :func:`from_plain` is its inverse."""
    fields = getattr(msg, "get_fields_and_field_types", None)
    if fields is not None:
        return {name: to_plain(getattr(msg, name)) for name in fields()}
    if isinstance(msg, (list, tuple, array.array, np.ndarray)):
        return [to_plain(v) for v in msg]
    if isinstance(msg, np.generic):
        return msg.item()
    return msg  # a scalar (a ``byte`` field's bytes included)


def _element_class(type_text: str) -> type | None:
    """The message class of a sequence's or array's elements (``sequence<geometry_msgs/Pose>``,
    ``geometry_msgs/Point[3]``), or None for primitive elements."""
    import importlib

    inner = type_text.split("<", 1)[1].split(",")[0].rstrip(">") if "<" in type_text else type_text.split("[")[0]
    if "/" not in inner:
        return None
    pkg, name = inner.split("/")[0], inner.split("/")[-1]
    cls: type = getattr(importlib.import_module(f"{pkg}.msg"), name)
    return cls


def from_plain(cls: type, data: object) -> object:
    """The message of class ``cls`` that ``data`` (as :func:`to_plain` gives) describes.
    Raises TypeError/ValueError/AssertionError where the type cannot hold a value (a fixed
    array of another length)."""
    msg = cls()
    if not isinstance(data, dict):
        raise TypeError(f"{cls.__name__}: expected a mapping of fields, got {type(data).__name__}")
    types = msg.get_fields_and_field_types()
    for name, value in data.items():
        current = getattr(msg, name)
        if hasattr(current, "get_fields_and_field_types"):
            value = from_plain(type(current), value)
        elif isinstance(value, list):
            size = types[name].rsplit("[", 1)[1].rstrip("]") if types[name].endswith("]") else ""
            if size.isdigit() and len(value) != int(size):  # rclpy checks this only when told to
                raise ValueError(f"{cls.__name__}.{name} holds exactly {size} values, got {len(value)}")
            element = _element_class(types[name])
            if element is not None:
                value = [from_plain(element, v) for v in value]
        setattr(msg, name, value)
    return msg
