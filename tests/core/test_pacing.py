"""Simulator pacing: free running at the real-time factor, capped per tick, and lockstep that
never lets sim time run more than the stated lag ahead of the newest command."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pliant_core.errors import ConfigError
from pliant_core.pacing import AnswerGate, ClockPeriod, Pacer


def run(p: Pacer, walls: list[float], t: float = 0.0) -> tuple[float, list[int]]:
    taken = []
    for w in walls:
        n = p.steps(w, t)
        t += n * p.dt
        taken.append(n)
    return t, taken


def test_free_running_follows_wall_time_times_the_factor() -> None:
    p = Pacer(dt=0.004, real_time_factor=0.5, max_steps=100)
    t, _ = run(p, [0.01 * k for k in range(1, 201)])  # 2 s of wall time
    assert t == pytest.approx(1.0, abs=0.004)


def test_a_stall_slows_sim_time_instead_of_racing() -> None:
    p = Pacer(dt=0.01, real_time_factor=1.0, max_steps=2)
    t, taken = run(p, [0.01, 0.02, 1.02, 1.03])  # a 1 s stall between ticks 2 and 3
    assert taken == [1, 1, 2, 1]
    assert t == pytest.approx(0.05)


def test_lockstep_holds_sim_time_within_the_lag_of_the_oldest_source() -> None:
    p = Pacer(dt=0.01, real_time_factor=1.0, max_steps=100, max_lag_s=0.05)
    p.heard("finger 0", 0.0, wall=0.0)
    p.heard("finger 1", 0.0, wall=0.0)
    t, _ = run(p, [0.1, 0.2])
    assert t == pytest.approx(0.05), "waits for the commands answering sim time 0"
    assert p.held
    p.heard("finger 0", 0.05, wall=0.25)
    t, taken = run(p, [0.3], t)
    assert taken == [0], "finger 1 is still behind"
    p.heard("finger 1", 0.04, wall=0.3)
    t, taken = run(p, [0.31, 0.32], t)
    assert taken == [1, 1], "re-anchored while held: on at the wall pace, no catch-up burst"
    assert not p.held
    assert p.waited_s == pytest.approx(0.21), "held from wall 0.1 s until 0.31 s"
    t, taken = run(p, [0.4], t)
    assert t == pytest.approx(0.09), "up to the lag past the older source's command (0.04 s)"


def test_a_silent_source_is_released_after_the_wall_timeout() -> None:
    p = Pacer(dt=0.01, real_time_factor=1.0, max_steps=1000, max_lag_s=0.05, release_s=1.0)
    p.heard("controller", 0.0, wall=0.0)
    t, _ = run(p, [0.5, 0.9])
    assert t == pytest.approx(0.05)
    t, _ = run(p, [1.5], t)  # silent for 1.5 s of wall time: no longer waited for
    assert p.released == 1
    assert (p.take_released(), p.take_released()) == (1, 0), "handed out once, for one log line"
    assert t == pytest.approx(0.65), "free running from the last anchor"
    p.heard("controller", 0.75 - 1e-12, wall=1.5)  # it comes back: waited for again
    t, _ = run(p, [2.5], t)
    assert t == pytest.approx(0.80)


def test_commands_before_any_source_and_nan_stamps_do_not_hold() -> None:
    p = Pacer(dt=0.01, real_time_factor=1.0, max_steps=1000, max_lag_s=0.05)
    p.heard("x", math.nan, wall=0.0)
    t, _ = run(p, [0.5])
    assert t == pytest.approx(0.5)
    p.heard("x", 0.5, wall=0.5)
    p.heard("x", 0.2, wall=0.6)  # an older stamp arriving late does not move the source back
    t, _ = run(p, [1.0], t)
    assert t == pytest.approx(0.55)
    p.forget()
    t, _ = run(p, [1.1], t)
    assert t == pytest.approx(0.65)


@pytest.mark.parametrize("kw, name", [({"dt": 0.0}, "dt"), ({"real_time_factor": -1.0}, "real_time_factor"),
                                      ({"max_lag_s": math.nan}, "lockstep_max_lag_s"), ({"max_steps": 0}, "max_steps"),
                                      ({"release_s": 0.0}, "release_s")])
def test_bad_settings_are_refused_by_name(kw: dict[str, float], name: str) -> None:
    args = {"dt": 0.01, "real_time_factor": 1.0, "max_steps": 10, **kw}
    with pytest.raises(ConfigError, match=name):
        Pacer(**args)  # type: ignore[arg-type]


def test_answer_gate_answers_every_measurement_at_the_rate_or_slower_and_caps_faster_ones() -> None:
    rng = np.random.default_rng(7)
    jittered = 0.01 * np.arange(1, 501) + rng.uniform(-0.002, 0.002, 500)  # a 100 Hz driver, wall stamps
    gate = AnswerGate(0.01)
    assert all(gate.answer(float(t)) is not None for t in jittered), "100 Hz with jitter: every state"
    gate = AnswerGate(0.01)
    assert all(gate.answer(0.02 * k) is not None for k in range(1, 200)), "slower: every state"
    gate = AnswerGate(0.01)
    fast = [k * 0.001 for k in range(1, 2001)]  # 1 kHz for 2 s
    answered = [t for t in fast if gate.answer(t) is not None]
    assert 199 <= len(answered) <= 201, "at most one per period on average"
    assert np.diff(answered).min() >= 0.005 - 1e-12, "never closer than half a period"
    gate = AnswerGate(0.01)
    grid = [0.004 * k for k in range(1, 501)]  # a simulator with a 4 ms step, at 0.3x real time
    answered = [t for t in grid if gate.answer(t) is not None]
    gaps = np.diff(answered)
    assert abs(gaps.mean() - 0.01) < 5e-4 and gaps.max() <= 0.012 + 1e-9, "about the control rate"


def test_answer_gate_gives_the_data_time_between_answers_and_skips_repeats() -> None:
    gate = AnswerGate(0.01)
    assert gate.answer(1.0) == 0.01, "the first: one nominal period"
    assert gate.answer(1.0) is None, "the same state again (a paused or holding simulator)"
    assert gate.answer(0.5) is None, "an older one"
    assert gate.answer(float("nan")) is None
    assert gate.answer(1.002) is None, "too early for its slot"
    assert gate.answer(1.03) == pytest.approx(0.03), "dt is the data time between the answers"


def test_answer_gate_refuses_a_bad_period() -> None:
    for bad in (0.0, -1.0, float("inf")):
        with pytest.raises(ConfigError, match="period_s"):
            AnswerGate(bad)


def test_loop_latency_pairs_commands_with_the_state_they_answer() -> None:
    from pliant_core.pacing import LoopLatency

    lat = LoopLatency(keep=3)
    for k in range(5):
        lat.sent(k * 0.01, 100.0 + k * 0.01)
    lat.sent(0.04, 999.0)  # republished (paused): the first publication counts
    assert lat.answered(0.04, 100.045) == pytest.approx(0.005)
    assert lat.answered(0.03, 100.05) == pytest.approx(0.02)
    assert lat.answered(0.0, 100.06) is None and lat.unmatched == 1  # older than the 3 remembered
    assert lat.answered(0.02, 100.0) == 0.0  # clocks never make it negative
    window = lat.take()
    assert window["n"] == 3 and window["max_s"] == pytest.approx(0.02) and window["p50_s"] == pytest.approx(0.005)
    assert lat.take()["n"] == 0 and math.isnan(lat.take()["p99_s"])
    assert len(lat.total) == 3


def test_loop_latency_percentiles_are_nearest_rank() -> None:
    from pliant_core.pacing import LoopLatency

    p = LoopLatency.percentiles([float(i) for i in range(1, 101)])
    assert (p["p50_s"], p["p99_s"], p["max_s"], p["n"]) == (50.0, 99.0, 100.0, 100.0)


def test_stamps_from_the_far_future_or_before_time_are_refused() -> None:
    from pliant_core.stamps import stamp_problem

    assert stamp_problem(100.0, 100.0) is None
    assert stamp_problem(104.9, 100.0) is None, "a lagging sim clock is tolerated"
    assert "ahead of this node's clock" in (stamp_problem(2147483061.77, 100.0) or "")
    assert "negative" in (stamp_problem(-1.0, 100.0) or "")
    assert "not a time" in (stamp_problem(float("nan"), 100.0) or "")
    assert stamp_problem(3.0, 0.0) is None, "before the first /clock only the sign is checked"
    from pliant_core.stamps import time_problem

    assert time_problem(100, 999_999_999, 100.0) is None
    assert "nanoseconds must be below 1e9" in (time_problem(100, 1_500_000_000, 100.0) or "")
    assert "negative" in (time_problem(-5, 0, 100.0) or "")


def test_answer_gate_does_not_hand_out_a_gap_as_a_step() -> None:
    gate = AnswerGate(0.01)
    assert gate.answer(1.00) == 0.01 and gate.answer(1.01) == pytest.approx(0.01)
    assert gate.answer(1.09) == pytest.approx(0.08), "slow measurements: their own dt"
    assert gate.gaps == 0
    assert gate.answer(2.5) == 0.01, "a 1.41 s outage (a restarted simulator) is one period, not 1.41 s"
    assert gate.gaps == 1 and gate.last_gap_s == pytest.approx(1.41)
    assert gate.answer(2.51) == pytest.approx(0.01)


def test_one_command_for_many_fingers_counts_for_each() -> None:
    """heard_many (one command naming several fingers) holds sim time as heard() per finger:
    the oldest finger decides, an older stamp never moves a finger back, NaN is ignored."""
    p = Pacer(dt=0.01, real_time_factor=1.0, max_steps=1000, max_lag_s=0.05)
    p.heard_many([0, 1, 2], 0.3, wall=0.0)
    p.heard_many([1, 2], 0.1, wall=0.1)  # late and older: fingers 1 and 2 stay at 0.3
    p.heard_many([0], math.nan, wall=0.1)
    assert p.oldest_command(0.2) == pytest.approx(0.3)
    p.heard_many([0, 1], 0.5, wall=0.2)
    assert p.oldest_command(0.2) == pytest.approx(0.3), "finger 2 is still at 0.3"
    p.heard_many(range(3), 0.6, wall=0.3)
    assert p.oldest_command(0.3) == pytest.approx(0.6)


def calls_on_steps(period_s: float, steps_ns: list[int]) -> list[int]:
    p = ClockPeriod(period_s)
    return [t for t in steps_ns if p.due(t)]


def test_clock_period_runs_at_its_rate_on_a_stepped_clock_and_never_twice_on_one_step() -> None:
    steps = [k * 10_000_000 for k in range(1, 1001)]  # 10 s of 10 ms /clock steps
    for period_s, per_s in ((0.1, 10), (0.025, 40), (0.02, 50), (0.002, 100)):  # 2 ms: once per step
        calls = calls_on_steps(period_s, steps)
        assert len(calls) == pytest.approx(10 * per_s, abs=1), period_s
        assert len(set(calls)) == len(calls)
    # 40 Hz on 10 ms steps: 20 and 30 ms apart in turn, never further.
    gaps = np.diff(calls_on_steps(0.025, steps))
    assert set(gaps.tolist()) == {20_000_000, 30_000_000}


def test_clock_period_ticks_on_the_multiples_of_its_period_whenever_it_starts() -> None:
    """A replay of a run's /clock must tick at the run's instants, whatever /clock it saw first."""
    steps = [10_004_000_000 + k * 10_000_000 for k in range(300)]  # 10 ms steps, phase 4 ms
    run = calls_on_steps(0.1, steps)
    for late in (1, 7, 33):  # a planner that first sees the clock 10, 70, 330 ms later
        assert calls_on_steps(0.1, steps[late:]) == [t for t in run if t > steps[late]]
    assert {t % 100_000_000 for t in run} == {4_000_000}  # the first step past each 0.1 s


def test_clock_period_skips_what_a_stall_missed_and_keeps_its_phase() -> None:
    p = ClockPeriod(0.1)
    assert not p.due(1_000_000_000)  # the first time seen starts the count
    assert p.due(1_100_000_000)
    assert p.due(1_550_000_000)  # 0.45 s late: one call, not four
    assert not p.due(1_590_000_000)
    assert p.due(1_600_000_000)  # still on the 0.1 s grid from the start


def test_clock_period_restarts_when_the_clock_goes_back_and_waits_for_a_time() -> None:
    p = ClockPeriod(0.1)
    assert not p.due(0)  # no /clock yet
    assert not p.due(5_000_000_000)
    assert p.due(5_100_000_000)
    assert not p.due(1_000_000_000)  # a reset to 1 s: counting again from there
    assert not p.due(1_050_000_000)
    assert p.due(1_100_000_000)


@pytest.mark.parametrize("bad", [0.0, -1.0, float("nan"), float("inf")])
def test_clock_period_names_a_bad_period(bad: float) -> None:
    with pytest.raises(ConfigError, match="period_s"):
        ClockPeriod(bad)
