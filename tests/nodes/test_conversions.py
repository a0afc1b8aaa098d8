"""Message conversions round-trip exactly and reject malformed finger commands."""

from __future__ import annotations

import re
from typing import Any

import numpy as np
import pytest
from geometry_msgs.msg import PolygonStamped
from rclpy.serialization import deserialize_message, serialize_message
from rosbags.typesys import Stores, get_typestore
from sensor_msgs.msg import JointState
from std_msgs.msg import Header

from pliant_core.errors import InputError
from pliant_nodes import conversions as cv

RNG = np.random.default_rng(7)


def test_stamp_round_trip() -> None:
    for t in (0.0, 1.5, 123.000000001, 7.999999999):
        assert abs(cv.seconds_from_stamp(cv.stamp_from_seconds(t)) - t) < 1e-9
    assert cv.stamp_from_seconds(7.9999999999).nanosec <= 999_999_999


def test_geometry_round_trips_through_cdr() -> None:
    pts = RNG.normal(scale=0.05, size=(36, 2))
    h = cv.header(cv.stamp_from_seconds(2.25), "world")
    for make, read, tol in ((cv.pose_array, cv.points_from_pose_array, 0.0),
                            (cv.polygon_stamped, cv.points_from_polygon, 1e-8)):  # Point32 is float32
        msg = make(pts, h)
        back = deserialize_message(serialize_message(msg), type(msg))
        assert np.abs(read(back) - pts).max() <= tol
        assert back.header.frame_id == "world" and back.header.stamp.sec == 2


def test_finger_command_round_trip_both_modes() -> None:
    vals = RNG.normal(scale=0.01, size=(3, 2))
    for mode in ("position", "force"):
        msg = cv.finger_command(Header(), [4, 0, 2], vals, mode=mode)
        ids, back, got_mode = cv.parse_finger_joints(msg, 5)
        assert got_mode == mode and ids == [0, 2, 4]
        assert np.array_equal(back, vals[[1, 2, 0]])


@pytest.mark.parametrize(("fingers", "mode", "frame"), [([5], "force", "world"), ([0, 11, 3], "position", "w"),
                                                      ([35], "force", "a_much_longer_frame_name")])
def test_serialized_finger_commands_equal_built_ones(fingers: list[int], mode: str, frame: str) -> None:
    """The raw commands the finger controllers publish decode to exactly the JointState that
    finger_command builds, every time (no value of an earlier command survives)."""
    writer = cv.FingerCommandWriter(fingers, mode, frame)
    for t in (0.0, 1.25, 123456.000000001, 2.0**31 - 1.5):
        stamp = cv.stamp_from_seconds(t)
        vals = RNG.normal(scale=3.0, size=(len(fingers), 2))
        got = deserialize_message(writer.serialize(stamp, vals), JointState)
        want = cv.finger_command(cv.header(stamp, frame), fingers, vals, mode=mode)
        assert got == want
        ids, back, got_mode = cv.parse_finger_joints(got, 36)
        order = np.argsort(fingers)
        assert got_mode == mode and ids == sorted(fingers) and np.array_equal(back, vals[order])
    with pytest.raises(ValueError, match="2 values expected, got 4"):
        cv.FingerCommandWriter([1], "force", "world").serialize(cv.stamp_from_seconds(0.0), np.zeros((2, 2)))


@pytest.mark.parametrize(("n", "frame"), [(1, "world"), (3, "w"), (36, "a_much_longer_frame_name")])
def test_serialized_finger_states_equal_built_ones(n: int, frame: str) -> None:
    """The simulator's raw fingers/state decodes to exactly the JointState finger_state builds,
    each time (no value of an earlier state survives); NaN and infinities pass as they are."""
    writer = cv.FingerStateWriter(range(n), frame)
    for t in (0.0, 1.25, 2.0**31 - 1.5):
        stamp = cv.stamp_from_seconds(t)
        p, v, f = (RNG.normal(size=(n, 2)) for _ in range(3))
        f[0, 0] = np.inf
        got = deserialize_message(writer.serialize(stamp, p, v, f), JointState)
        want = cv.finger_state(cv.header(stamp, frame), p, v, f)
        assert got == want
    with pytest.raises(ValueError, match=f"{2 * n} values expected, got {2 * n + 2}"):
        writer.serialize(cv.stamp_from_seconds(0.0), np.zeros((n + 1, 2)), np.zeros((n, 2)), np.zeros((n, 2)))


@pytest.mark.parametrize(("n", "frame"), [(1, ""), (36, "world"), (144, "odd")])
def test_serialized_polygons_equal_built_ones(n: int, frame: str) -> None:
    writer = cv.PolygonWriter(n, frame)
    for t in (0.0, 7.5, 2.0**31 - 1.5):
        stamp = cv.stamp_from_seconds(t)
        pts = RNG.normal(scale=0.05, size=(n, 2))
        got = deserialize_message(writer.serialize(stamp, pts), PolygonStamped)
        want = deserialize_message(serialize_message(cv.polygon_stamped(pts, cv.header(stamp, frame))), PolygonStamped)
        assert got == want  # (both rounded to float32 on the wire)
        assert np.allclose(cv.points_from_polygon(got), pts, atol=1e-8)  # float32 on the wire
    with pytest.raises(ValueError, match=rf"\({n}, 2\) points expected"):
        writer.serialize(cv.stamp_from_seconds(0.0), np.zeros((n + 1, 2)))


@pytest.mark.parametrize("make", [
    lambda: (cv.FingerCommandWriter([4], "position", "world"), lambda w, st: w.serialize(st, RNG.normal(size=(1, 2)))),
    lambda: (cv.FingerCommandWriter(range(36), "force", "w"), lambda w, st: w.serialize(st, RNG.normal(size=(36, 2)))),
    lambda: (cv.FingerStateWriter(range(3), "world"), lambda w, st: w.serialize(st, *RNG.normal(size=(3, 3, 2)))),
    lambda: (cv.PolygonWriter(36, "odd"), lambda w, st: w.serialize(st, RNG.normal(size=(36, 2)))),
])
def test_writers_messages_are_exactly_as_long_as_their_fields(make: Any) -> None:
    """What the writers publish is read by rosbags (as the bag tools read a recorded run) to the
    same message, with no bytes over: rclpy's serialize_message had left 8 junk bytes after a
    finger command (its empty velocity and effort) and rosbags refused every recorded command."""
    store = get_typestore(Stores.ROS2_JAZZY)
    writer, write = make()
    msgtype = "geometry_msgs/msg/PolygonStamped" if isinstance(writer, cv.PolygonWriter) \
        else "sensor_msgs/msg/JointState"
    raw = bytes(write(writer, cv.stamp_from_seconds(3.5)))
    read = store.deserialize_cdr(raw, msgtype)
    assert read.header.stamp.sec == 3 and read.header.stamp.nanosec == 500_000_000
    assert len(raw) == len(store.serialize_cdr(read, msgtype)), "as many bytes as rosbags writes for it"
    with pytest.raises(Exception):  # noqa: B017 - the type support's own error: one byte short is too few
        deserialize_message(raw[:-1], JointState if msgtype.endswith("JointState") else PolygonStamped)


def test_serialized_exactly_cuts_only_what_no_field_uses() -> None:
    msg = JointState(name=["abc"], position=[1.0])  # velocity and effort empty
    raw = cv.serialized_exactly(msg)
    assert len(serialize_message(msg)) - len(raw) == 8, "rclpy's buffer counted 4 bytes per empty double sequence"
    assert deserialize_message(raw, JointState) == msg
    full = JointState(name=["a"], position=[1.0], velocity=[2.0], effort=[3.0])
    assert cv.serialized_exactly(full) == serialize_message(full), "nothing over: nothing cut"


def test_finger_motion_reads_only_the_wanted_fingers() -> None:
    p, v, f = (RNG.normal(size=(4, 2)) for _ in range(3))
    p[0, 0] = np.nan  # another finger's NaN
    msg = deserialize_message(serialize_message(cv.finger_state(Header(), p, v, f)), JointState)
    pos, vel = cv.parse_finger_motion(msg, [2, 1])
    assert np.array_equal(pos, p[[2, 1]]) and np.array_equal(vel, v[[2, 1]])
    with pytest.raises(InputError, match="NaN"):
        cv.parse_finger_motion(msg, [0])
    with pytest.raises(InputError, match=r"lacks finger\(s\) \[7\]"):
        cv.parse_finger_motion(msg, [7])


def test_finger_state_parses_by_field() -> None:
    p, v, f = (RNG.normal(size=(2, 2)) for _ in range(3))
    msg = cv.finger_state(Header(), p, v, f)
    for field, arr in (("position", p), ("velocity", v), ("effort", f)):
        ids, back, _ = cv.parse_finger_joints(msg, 2, field)
        assert ids == [0, 1] and np.array_equal(back, arr)


@pytest.mark.parametrize(
    ("msg", "message"),
    [
        (JointState(name=["finger_0/x", "finger_0/y"], position=[0.0, float("nan")]), "NaN"),
        (JointState(name=["finger_0/x", "finger_0/y"], effort=[float("-inf"), 0.0]), "NaN or infinite"),
        (JointState(name=["finger_0/x", "finger_0/y"], effort=[0.0, 2e4]), "effort 2e.04 beyond the sanity bound"),
        (JointState(name=["finger_0/x", "finger_0/y"], position=[-1e300, 0.0]), "position 1e.300 beyond"),
        (JointState(name=["finger_0/x", "finger_0/y"], position=[0.0]), "2 names but 1 position"),
        (JointState(name=["finger_0/x"], position=[0.0]), r"missing finger_0/y"),
        (JointState(name=["finger_7/x", "finger_7/y"], position=[0.0, 0.0]), "finger 7 does not exist"),
        (JointState(name=["thumb/x", "thumb/y"], position=[0.0, 0.0]), "bad joint name 'thumb/x'"),
        (JointState(name=["finger_0/x", "finger_0/x"], position=[0.0, 0.0]), "given twice"),
        (JointState(name=["finger_0/x", "finger_0/y"]), "either position"),
        (JointState(name=["finger_0/x", "finger_0/y"], position=[0.0, 0.0], effort=[0.0, 0.0]), "not both"),
    ],
)
def test_malformed_finger_commands(msg: JointState, message: str) -> None:
    with pytest.raises(InputError, match=message):
        cv.parse_finger_joints(msg, 3)


def test_contacts_round_trip_with_push_directions_as_yaw() -> None:
    from geometry_msgs.msg import PointStamped, PoseArray

    angles = RNG.uniform(-np.pi, np.pi, 3)
    u = np.stack([np.cos(angles), np.sin(angles)], axis=1)
    pts = RNG.normal(scale=0.05, size=(3, 2))
    msg = cv.contacts_pose_array(pts, u, cv.header(cv.stamp_from_seconds(1.0), "world"))
    back_p, back_u = cv.parse_contacts(deserialize_message(serialize_message(msg), PoseArray))
    assert np.array_equal(back_p, pts) and np.abs(back_u - u).max() < 1e-12
    msg.poses[1].orientation.x = 0.5
    with pytest.raises(InputError, match="rotation about z"):
        cv.parse_contacts(msg)
    msg.poses[1].position.x = float("nan")
    with pytest.raises(InputError, match="NaN"):
        cv.parse_contacts(msg)
    with pytest.raises(InputError, match="non-finite"):
        cv.point_from_msg(cv.point_stamped(np.array([np.inf, 0.0]), cv.header(cv.stamp_from_seconds(0.0), "w")))
    assert np.array_equal(cv.point_from_msg(PointStamped()), np.zeros(2))


def test_needle_pose_and_estimate_round_trips() -> None:
    from geometry_msgs.msg import PoseStamped, PoseWithCovarianceStamped

    from pliant_core.needle.kinematics import pose_from_q

    for _ in range(20):
        q = np.concatenate([RNG.normal(scale=0.05, size=3), RNG.uniform(-3.0, 3.0, 3)])
        g = pose_from_q(q)
        h = cv.header(cv.stamp_from_seconds(1.0), "world")
        back = deserialize_message(serialize_message(cv.pose_stamped(g, h)), PoseStamped)
        assert np.abs(cv.matrix_from_pose(back.pose) - g).max() < 1e-12
    P = np.diag([1e-6, 2e-6, 3e-6, 1e-4, 2e-4, 3e-4])
    P[0, 4] = P[4, 0] = 5e-6
    est = deserialize_message(serialize_message(cv.estimate_msg(g, P, h)), PoseWithCovarianceStamped)
    cov = np.asarray(est.pose.covariance).reshape(6, 6)
    assert np.array_equal(cov, P), "the filter's error covariance is already in ROS's convention (world axes)"
    assert np.abs(cv.matrix_from_pose(est.pose.pose) - g).max() < 1e-12
    bad = cv.pose_stamped(np.eye(4), h)
    bad.pose.orientation.w = 2.0
    with pytest.raises(InputError, match="norm"):
        cv.matrix_from_pose(bad.pose)
    for far in (1e300, -11.0):  # a 1e300 estimate once made the controller stop "at inf mm from the target"
        bad = cv.pose_stamped(np.eye(4), h)
        bad.pose.position.y = far
        with pytest.raises(InputError, match="beyond the 10 m sanity bound"):
            cv.matrix_from_pose(bad.pose)
    cmd = cv.needle_joints(h, [0.005, -1.0])
    assert cv.parse_needle_velocity(cmd) == (0.005, -1.0)
    state = cv.needle_joints(h, [0.005, -1.0], [0.02, 3.0])
    assert cv.parse_needle_state(state) == (0.005, -1.0, (0.02, 3.0))
    for velocities, positions, what in (([0.005, 0.0], [1e300, 0.0], "insertion 1e+300 m"),
                                        ([0.005, 0.0], [0.0, float("nan")], "rotation nan rad"),
                                        ([-1e300, 0.0], [0.0, 0.0], "insertion speed -1e+300 m/s")):
        with pytest.raises(InputError, match=re.escape(f"needle joint state: {what} is not finite or beyond")):
            cv.parse_needle_state(cv.needle_joints(h, velocities, positions))
    cmd.name = ["insertion"]
    with pytest.raises(InputError, match="needle joints"):
        cv.parse_needle_velocity(cmd)


def _joint_states() -> list[JointState]:
    p, v, f = (RNG.normal(size=(36, 2)) for _ in range(3))
    out = [cv.finger_state(cv.header(cv.stamp_from_seconds(12.5), "world"), p, v, f),
           cv.finger_state(cv.header(cv.stamp_from_seconds(0.0), ""), p[:3], v[:3], f[:3], fingers=[9, 10, 200]),
           cv.finger_command(cv.header(cv.stamp_from_seconds(3.0), "odd_frame"), [5, 17], f[:2], mode="force"),
           cv.finger_command(cv.header(cv.stamp_from_seconds(2.0**31 - 1.0), "w"), [1], p[:1], mode="position"),
           JointState(name=["a", "bb", "ccc"], position=[1.0, float("nan"), -0.0], effort=[float("inf")] * 3),
           JointState()]
    return out


def test_raw_joint_state_reader_matches_the_type_support() -> None:
    """Every field the reader returns equals the middleware's own deserialization — first
    sight of a layout (verified) and the cached path alike."""
    reader = cv.JointStateReader()
    for _ in range(3):
        for msg in _joint_states():
            raw = serialize_message(msg)
            got = reader.read(raw)
            assert isinstance(got, cv.RawJointState)
            assert (got.header.stamp.sec, got.header.stamp.nanosec) == (msg.header.stamp.sec, msg.header.stamp.nanosec)
            assert got.header.frame_id == msg.header.frame_id and got.name == tuple(msg.name)
            for field in ("position", "velocity", "effort"):
                assert np.asarray(getattr(msg, field)).tobytes() == getattr(got, field).astype("<f8").tobytes()
    assert reader.enabled and reader.fallbacks == 0
    msg = _joint_states()[0]
    state = reader.read(serialize_message(msg))
    pairs = zip(cv.parse_finger_state(state), cv.parse_finger_state(msg), strict=True)
    assert all(np.array_equal(a, b) for a, b in pairs)


def test_raw_joint_state_reader_falls_back_on_what_it_cannot_read() -> None:
    reader = cv.JointStateReader()
    raw = bytearray(serialize_message(_joint_states()[2]))
    raw[1] = 7  # another encapsulation: not this reader's to read, the type support decides
    assert isinstance(reader.read(bytes(raw)), JointState)
    assert reader.fallbacks == 1 and reader.enabled
    with pytest.raises(Exception):  # noqa: B017 - the type support's own error, whatever it is
        reader.read(b"\x00\x01\x00\x00" + b"\xff" * 40)  # a string length past the end
    assert reader.fallbacks == 2


def test_raw_joint_state_reader_switches_off_when_it_disagrees(monkeypatch: pytest.MonkeyPatch) -> None:
    reader = cv.JointStateReader()
    real = cv.JointStateReader._view

    def wrong(raw: bytes, e: str, sec: int, nanosec: int, lay: object) -> cv.RawJointState:
        got = real(raw, e, sec, nanosec, lay)  # type: ignore[arg-type]
        return cv.RawJointState(cv.RawHeader(cv.RawStamp(sec + 1, nanosec), got.header.frame_id), got.name,
                                got.position, got.velocity, got.effort)

    monkeypatch.setattr(cv.JointStateReader, "_view", staticmethod(wrong))
    msg = _joint_states()[0]
    got = reader.read(serialize_message(msg))
    assert isinstance(got, JointState) and got.header.stamp.sec == msg.header.stamp.sec
    assert not reader.enabled and reader.fallbacks == 1


def test_raw_pose_points_reader_matches_the_type_support_and_falls_back() -> None:
    rng = np.random.default_rng(7)
    reader = cv.PosePointsReader()
    msgs = [cv.pose_array(rng.normal(size=(36, 2)), cv.header(cv.stamp_from_seconds(1.5), "world")),
            cv.pose_array(rng.normal(size=(3, 2)), cv.header(cv.stamp_from_seconds(2.0), "odd_frame")),
            cv.pose_array(np.zeros((0, 2)), cv.header(cv.stamp_from_seconds(0.0), "")),
            cv.contacts_pose_array(rng.normal(size=(3, 2)), np.eye(2)[[0, 1, 0]], cv.header(cv.stamp_from_seconds(0.0),
                                                                                             "ab"))]
    for _ in range(2):  # first sight of each layout (verified), then the cached path
        for msg in msgs:
            frame, pts = reader.read(serialize_message(msg))
            assert frame == msg.header.frame_id
            assert pts.tobytes() == cv.points_from_pose_array(msg).tobytes()
    assert reader.enabled and reader.fallbacks == 0
    raw = bytearray(serialize_message(msgs[1]))
    raw[1] = 7  # another encapsulation: the type support decides
    frame, pts = reader.read(bytes(raw))
    assert reader.fallbacks == 1 and reader.enabled and frame == "odd_frame" and pts.shape == (3, 2)
    with pytest.raises(Exception):  # noqa: B017 - the type support's own error, whatever it is
        reader.read(b"\x00\x01\x00\x00" + b"\xff" * 40)
    assert reader.fallbacks == 2


def test_raw_pose_points_reader_switches_off_when_it_disagrees(monkeypatch: pytest.MonkeyPatch) -> None:
    reader = cv.PosePointsReader()
    monkeypatch.setattr(cv, "points_from_pose_array", lambda msg: np.ones((len(msg.poses), 2)))
    msg = cv.pose_array(np.zeros((4, 2)), cv.header(cv.stamp_from_seconds(1.0), "world"))
    _, pts = reader.read(serialize_message(msg))
    assert not reader.enabled and reader.fallbacks == 1 and np.array_equal(pts, np.ones((4, 2)))


def same_fields(a: object, b: object) -> bool:
    """Field for field equal, NaN included. (Not the serialized bytes: CDR leaves its alignment
    padding unset, so two serializations of one default PolygonStamped differed at byte 17.)"""
    return repr(cv.to_plain(a)) == repr(cv.to_plain(b)) and type(a) is type(b)


def test_plain_data_round_trips_every_contract_type() -> None:
    from pliant_core.contract import load_contract
    from pliant_nodes.interfaces import message_class

    for spec in load_contract().topics.values():
        cls = message_class(spec.type)
        msg = cls()
        plain = cv.to_plain(msg)
        assert isinstance(plain, dict)
        back = cv.from_plain(cls, plain)
        assert same_fields(back, msg), spec.type


def test_plain_data_keeps_values_and_refuses_a_fixed_array_of_another_length() -> None:
    from geometry_msgs.msg import PoseArray, PoseWithCovarianceStamped

    js = JointState(name=["a", "b"], position=[1.0, float("nan")], velocity=[0.5, 2.0])
    js.header.stamp.sec, js.header.frame_id = -5, "world"
    back = cv.from_plain(JointState, cv.to_plain(js))
    assert same_fields(back, js)
    poses = cv.pose_array(RNG.normal(size=(3, 2)), cv.header(cv.stamp_from_seconds(1.0), "world"))
    assert same_fields(cv.from_plain(PoseArray, cv.to_plain(poses)), poses)
    plain = cv.to_plain(PoseWithCovarianceStamped())
    plain["pose"]["covariance"] = [0.0] * 35
    with pytest.raises(ValueError, match="covariance holds exactly 36 values, got 35"):
        cv.from_plain(PoseWithCovarianceStamped, plain)
