"""The needle controller's decisions (pliant_core.needle.supervisor), as the node and the
experiment mode both run them: deterministic, no ROS, no clock."""

from __future__ import annotations

import numpy as np
import pytest

from pliant_core.needle.supervisor import REORDER_S, NeedleSupervisor
from pliant_core.needle.task import CONTROLLER_PARAMS, make_steering
from pliant_core.params import resolve_table

AHEAD = np.array([0.0, 0.0, 0.08])  # straight ahead of the entry pose (tip at the origin, heading +z)


def supervisor(**params: object) -> NeedleSupervisor:
    p = resolve_table(CONTROLLER_PARAMS, dict(params), "needle_controller")
    return NeedleSupervisor(make_steering(p), p)


def tip(z: float = 0.0) -> np.ndarray:
    g = np.eye(4)
    g[2, 3] = z
    return g


def test_it_waits_for_a_target_and_an_estimate_then_for_the_start_delay() -> None:
    s = supervisor(start_delay_s=1.0)
    assert s.tick(0.0).state == "waiting"
    assert s.on_target(AHEAD) is None
    assert s.tick(0.1).state == "waiting", "no estimate yet"
    s.on_estimate(0.2, tip())
    s.on_joints(0.2, 0.0, (0.0, 0.0))
    assert s.tick(0.2).state == "delay" and s.tick(1.1).state == "delay"
    s.on_estimate(1.2, tip())
    s.on_joints(1.2, 0.0, (0.0, 0.0))
    d = s.tick(1.25)
    assert d.state == "moving" and d.u1 == pytest.approx(CONTROLLER_PARAMS["insertion_speed"].default)


def test_an_estimate_is_stale_by_the_stages_time_not_by_a_clock_running_ahead() -> None:
    """A loaded process: its clock at 5 s, its queued joint states at 1.2 s. By the joint states
    the estimate (1.0 s) is 0.2 s old — fresh; by the clock it would be 4 s old."""
    s = supervisor()
    s.on_target(AHEAD)
    s.on_estimate(1.0, tip())
    s.on_joints(1.2, 0.0, (0.0, 0.0))
    assert s.tick(5.0).state == "moving"
    s.on_joints(1.6, 0.005, (0.002, 0.0))
    d = s.tick(5.1)
    assert d.state == "stale" and (d.u1, d.u2) == (0.0, 0.0) and "0.60 s old" in d.message
    t = supervisor()
    t.on_target(AHEAD)
    t.on_estimate(1.0, tip())
    assert t.tick(1.4).state == "moving" and t.tick(1.6).state == "stale", "no joint states: the clock judges"


def test_inputs_out_of_order_are_refused_not_applied() -> None:
    s = supervisor()
    assert s.on_estimate(3.0, tip(0.01)) is None
    assert s.on_estimate(2.5, tip(0.02)) is None, "a measurement update after a later-stamped prediction"
    refused = s.on_estimate(2.5 - REORDER_S - 0.1, tip(0.03))
    assert refused is not None and "behind the newest" in refused and s.g is not None and s.g[2, 3] == 0.02
    assert s.on_joints(1.0, 0.001, (0.01, 0.0)) is None
    assert s.on_joints(1.0, 0.002, (0.02, 0.0)) is None and s.speed == 0.001, "the same stamp again: kept"
    refused = s.on_joints(0.9, 0.003, (0.03, 0.0))
    assert refused is not None and "older than" in refused and s.insertion == 0.01
    for bad in ([np.nan, 0.0, 0.08], [1e300, 0.0, 0.0], [0.0, 0.0]):
        refused = s.on_target(bad)
        assert refused is not None and "the needle does not move on it" in refused and s.target is None


def test_the_stop_latches_and_the_run_is_reported_once_the_stage_is_at_rest() -> None:
    s = supervisor()
    s.on_target(AHEAD)
    s.on_estimate(1.0, tip(0.0799))  # at the target's plane
    s.on_joints(1.0, 0.005, (0.0799, 0.0))
    d = s.tick(1.0)
    assert d.state == "stop" and d.stop == "reached" and "by the estimate" in d.message
    s.on_estimate(1.1, tip(0.0))  # anything later changes nothing
    assert [s.tick(1.1 + 0.02 * i).report for i in range(3)] == [False] * 3, "the stage still moves"
    s.on_joints(1.2, 0.0, (0.08, 0.0))
    ticks = [s.tick(1.3 + 0.02 * i) for i in range(3)]
    assert [d.report for d in ticks] == [True, False, False] and all(d.state == "stopped" for d in ticks)
    assert all((d.u1, d.u2) == (0.0, 0.0) for d in ticks)
    m = s.metrics()
    assert m["reached"] == 1.0 and m["controller_estimated_error_m"] == pytest.approx(0.08)


def test_a_bad_state_commands_nothing_and_latency_counts_each_estimate_once() -> None:
    s = supervisor()
    s.on_target(AHEAD)
    bad = tip()
    bad[0, 3] = np.nan
    s.on_estimate(1.0, bad)
    d = s.tick(1.0)
    assert d.state == "error" and (d.u1, d.u2) == (0.0, 0.0) and "not finite" in d.message
    s.on_estimate(2.0, tip())
    for now in (2.05, 2.07, 2.09):
        assert s.tick(now).state == "moving"
    assert list(s.latency) == [pytest.approx(0.05)], "the first command on an estimate answers it"
    assert s.metrics()["loop_latency_p50_s"] == pytest.approx(0.05) and s.metrics()["reached"] == 0.0
