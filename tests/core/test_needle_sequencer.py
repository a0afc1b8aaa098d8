"""The needle EKF's input sequencing (pliant_core.needle.sequencer), as the needle_ekf node
runs it, on made-up timelines: which data the filter takes, in which order, and what it
publishes when. Deterministic: no ROS, no clock, no threads."""

from __future__ import annotations

import numpy as np
import pytest

from pliant_core.needle.kinematics import step_pose
from pliant_core.needle.sequencer import EkfSequencer, Estimate
from pliant_core.needle.task import EKF_PARAMS, entry_pose, make_ekf
from pliant_core.params import resolve_table

P = resolve_table(EKF_PARAMS, {}, "needle_ekf")
SPEED, KAPPA = 0.005, float(P["curvature"])
JOINT_DT, TRACKER_DT = 0.01, 0.025


def sequencer(**kw: float) -> EkfSequencer:
    args = {"tracker_rate_hz": 40.0, "input_wait_s": 0.5, "stale_timeout_s": 0.25, **kw}
    return EkfSequencer(make_ekf(P), entry_pose(P), speed_sanity=(0.1, 10.0), **args)  # type: ignore[arg-type]


def timeline(duration: float) -> tuple[list[tuple[float, float]], list[tuple[float, np.ndarray]]]:
    """(joint states: stamp, insertion) at 100 Hz and (tracker: stamp, true tip) at 40 Hz of a
    needle inserted at 5 mm/s without rotation."""
    joints: list[tuple[float, float]] = []
    poses: list[tuple[float, np.ndarray]] = []
    for k in range(round(duration / JOINT_DT) + 1):
        t = k * JOINT_DT
        joints.append((t, SPEED * t))
        if k > 0 and abs(t / TRACKER_DT - round(t / TRACKER_DT)) < 1e-9:  # every 2.5 joint states
            poses.append((t, step_pose(entry_pose(P), SPEED, 0.0, KAPPA, t)[:3, 3].copy()))
    return joints, poses


def feed_joint(s: EkfSequencer, t: float, x: float, wall: float | None = None) -> None:
    s.on_joints(t, (SPEED, 0.0), (x, 0.0), t if wall is None else wall)


def test_a_measurement_waits_for_its_inputs_so_arrival_order_does_not_matter() -> None:
    """Two deliveries of the same data: joint states first, or each pose 60 ms before the joint
    states that cover it. The published estimates are the same, bit for bit."""
    joints, poses = timeline(1.0)
    first, second = sequencer(), sequencer()
    for t, x in joints:
        feed_joint(first, t, x)
        for tp, z in poses:
            if abs(tp - t) < 1e-9:
                first.on_measurement(tp, z)
    events = sorted([(t, 1, ("j", x)) for t, x in joints] + [(t - 0.06, 0, ("m", z)) for t, z in poses],
                    key=lambda e: (e[0], e[1]))
    for _, _, (kind, v) in events:
        if kind == "j":
            t = next(t for t, x in joints if x is v)
            feed_joint(second, t, v)  # type: ignore[arg-type]
        else:
            tp = next(tp for tp, z in poses if z is v)
            second.on_measurement(tp, v)  # type: ignore[arg-type]
    a, b = first.take()[0], second.take()[0]
    assert len(a) == len(b) >= len(poses) - P["confirm_after"]
    for x, y in zip(a, b, strict=True):
        assert x.t == y.t and np.array_equal(x.g, y.g) and np.array_equal(x.P, y.P)
    assert first.late == second.late == 0
    assert np.linalg.norm(a[-1].g[:3, 3] - poses[-1][1]) < 1e-4


def test_nothing_is_published_before_the_track_is_confirmed() -> None:
    joints, poses = timeline(0.3)
    s = sequencer()
    counts = []
    for (tp, z) in poses:
        for t, x in joints:
            if t <= tp + 1e-9 and (s.last_joint is None or t > s.last_joint[0]):
                feed_joint(s, t, x)
        s.on_measurement(tp, z)
        estimates, notes = s.take()
        counts.append(len(estimates))
        if any("track confirmed" in n.text for n in notes):
            assert counts[:-1] == [0] * (len(counts) - 1) and len(counts) == P["confirm_after"]
    assert counts[P["confirm_after"] - 1:] == [1] * (len(counts) - P["confirm_after"] + 1) and s.mode == "tracking"


def test_silent_joint_states_release_the_waiting_measurement_with_the_last_speeds() -> None:
    joints, poses = timeline(0.5)
    s = sequencer()
    for t, x in joints:
        feed_joint(s, t, x, wall=t)
    s.take()
    s.on_measurement(0.6, poses[-1][1])  # beyond the last joint state (0.5 s)
    s.tick(now=0.6, wall=0.9)
    assert s.pending and s.late == 0, "within input_wait_s of the last joint state: it waits"
    s.tick(now=0.6, wall=1.05)
    _, notes = s.take()
    assert not s.pending and s.late == 1 and s.t_filter == 0.6
    assert any("did not come within input_wait_s" in n.text for n in notes)


def test_a_drop_out_publishes_predictions_by_the_joint_time_then_withholds_them() -> None:
    """The tracker stops at 0.5 s, the joint states go on. Predictions are published from 1.5
    tracker periods on, stamped with the newest joint state — not the clock, which runs ahead
    under a backlog — and none past stale_timeout_s: the controller then stops."""
    joints, poses = timeline(1.0)
    s = sequencer()
    withheld = 0
    for t, x in joints:
        feed_joint(s, t, x)
        for tp, z in poses:
            if abs(tp - t) < 1e-9 and tp <= 0.5 + 1e-9:
                s.on_measurement(tp, z)
        if t > 0.5 and round(t / JOINT_DT) % 2 == 0:
            s.take()
            s.tick(now=t + 5.0, wall=t)  # the clock 5 s ahead of the data
            estimates, notes = s.take()
            withheld += sum("estimates withheld" in n.text for n in notes)
            since = t - 0.5
            if since < 1.5 * TRACKER_DT - 1e-9:
                assert estimates == [] and s.mode == "tracking"
            elif since <= 0.25 + 1e-9:
                assert [e.t for e in estimates] == [pytest.approx(t)] and estimates[0].predicted
                assert s.mode == "predicting"
                true = step_pose(entry_pose(P), SPEED, 0.0, KAPPA, t)[:3, 3]
                assert np.linalg.norm(estimates[0].g[:3, 3] - true) < 2e-4, "carried on the stage's motion"
            else:
                assert estimates == [] and s.mode == "stale"
    assert withheld == 1, "said once, when it turns stale"
    assert s.t_filter == pytest.approx(0.5), "the filter itself waits for data that may still come"


def test_bad_joint_states_and_old_poses_are_refused_with_a_reason() -> None:
    s = sequencer()
    feed_joint(s, 1.0, 0.005)
    feed_joint(s, 0.9, 0.004)
    feed_joint(s, 1.01, 0.5)  # 49.5 m/s by its positions: beyond the 0.1 m/s sanity bound
    _, notes = s.take()
    texts = [n.text for n in notes]
    assert any("older than 1.000 s" in t for t in texts) and any("beyond the sanity bounds" in t for t in texts)
    assert s.last_joint == (1.0, (0.005, 0.0))
    s.on_measurement(0.5, np.zeros(3))
    assert s.take()[1][0].text == "tracker pose older than the filter: ignored" and not s.pending


def test_the_input_history_keeps_the_encoders_increments() -> None:
    s = sequencer()
    s.on_joints(0.0, (0.0, 0.0), (0.0, 0.0), 0.0)
    s.on_joints(0.1, (0.009, 0.0), (0.0004, 0.0), 0.1)  # reported 9 mm/s, moved 4 mm/s on average
    assert s.inputs_t == [0.0, 0.1] and s.inputs_u[0] == pytest.approx((0.004, 0.0)) and s.inputs_u[1] == (0.009, 0.0)
    assert isinstance(Estimate(0.0, np.eye(4), np.eye(6)).predicted, bool)
