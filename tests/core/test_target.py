"""Target-point core (SPEC §3): feasibility, push-only allocation, optimal contacts and the
passivity property, convergence, per-finger independence, metrics and traces."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from pliant_core.deformable import disc_mesh
from pliant_core.deformable.config import build_simulator, replace_fingers
from pliant_core.errors import ConfigError, InputError, PlanningError
from pliant_core.target_point.contacts import (
    PushAllocator,
    allocate,
    null_vector,
    optimal_contacts,
    positively_spanning,
)
from pliant_core.target_point.control import LineTrajectory, PassivityPort, TargetGains, TargetPI
from pliant_core.target_point.experiment import TargetResult, run_target_experiment
from pliant_core.target_point.task import (
    TargetFinger,
    TargetMetrics,
    TargetTrace,
    line_offsets,
    plan_contacts,
    share_laws,
)

MESH = disc_mesh(0.05, 36)
B, N = MESH.boundary, MESH.inward_normals()


def echo_peers(f: TargetFinger, t: float) -> None:
    """The other two fingers tell f its own integral: peers that agree exactly (one finger alone)."""
    integral, _ = f.shared()
    for j in range(3):
        if j != f.index:
            f.hear(j, t, integral, True)


def unit(a: float) -> np.ndarray:
    return np.array([math.cos(a), math.sin(a)])


def test_null_vector_identity_and_positive_spanning() -> None:
    rng = np.random.default_rng(4)
    u = np.stack([unit(a) for a in rng.uniform(0, 2 * np.pi, 3)])
    n = null_vector(u)
    assert np.abs(n @ u).max() < 1e-15
    assert positively_spanning(np.stack([unit(0), unit(2.1), unit(4.2)]))
    assert not positively_spanning(np.stack([unit(0), unit(1.0), unit(2.0)])), "all in one half-plane"
    assert not positively_spanning(np.stack([unit(0), unit(np.pi), unit(1.0)])), "two opposite + one: degenerate"


def test_allocation_is_push_only_exact_and_least_norm() -> None:
    u = np.stack([unit(0.3), unit(2.5), unit(4.4)])
    rng = np.random.default_rng(5)
    for _ in range(200):
        f = rng.normal(size=2)
        lam = allocate(u, f)
        assert np.all(lam >= 0) and np.abs(u.T @ lam - f).max() < 1e-12
        n = null_vector(u)
        n *= np.sign(n[0])
        # No feasible move along the null direction lowers the norm.
        for s in (-1e-3, 1e-3):
            other = lam + s * n
            if np.all(other >= 0):
                assert other @ other >= lam @ lam - 1e-15
    pre = allocate(u, np.array([1.0, 0.0]), preload=0.2)
    assert pre.min() >= 0.2 - 1e-12 and np.abs(u.T @ pre - [1.0, 0.0]).max() < 1e-12
    with pytest.raises(PlanningError, match="do not positively span"):
        allocate(np.stack([unit(0), unit(0.5), unit(1.0)]), np.array([1.0, 0.0]))


def test_the_law_in_floats_is_its_vector_formula() -> None:
    """TargetPI computes in Python floats (numpy's per-call cost on 2-vectors was most of a
    controller's time): every step equals the law written with arrays — error, clipped
    integral, PI(D) force, push-only least-norm shares with preload, force limit — to 1e-12,
    with the limits active in some steps."""
    u = np.stack([unit(0.3), unit(2.5), unit(4.4)])
    g = TargetGains(kp=25.0, ki=50.0, kd=0.5, preload=0.02, force_limit=0.4, integral_limit=0.05)
    law = TargetPI(u, g)
    n = null_vector(u)
    n *= np.sign(n[0])
    integral = np.zeros(2)
    rng = np.random.default_rng(21)
    clipped = limited = 0
    for step in range(400):
        x, v, x_d, v_d = (rng.normal(scale=s, size=2) for s in (0.01, 0.02, 0.01, 0.02))
        dt, integrate = 0.01, step % 7 != 0
        e = x_d - x
        if integrate:
            integral = integral + e * dt
        lim = g.integral_limit / g.ki
        if np.linalg.norm(integral) > lim:
            integral = integral * (lim / np.linalg.norm(integral))
            clipped += 1
        force = g.kp * e + g.ki * integral + g.kd * (v_d - v)
        lam_p = np.linalg.lstsq(u.T, force, rcond=None)[0]
        ref = lam_p + max(float(np.max(-lam_p / n)), 0.0) * n
        ref = ref + max(0.0, float(np.max((g.preload - ref) / n))) * n
        if ref.max() > g.force_limit:
            ref = ref * (g.force_limit / ref.max())
            limited += 1
        got = law.update(x, tuple(v), x_d, v_d, dt, integrate=integrate)
        assert np.abs(got - ref).max() < 1e-12 and np.abs(law.integral - integral).max() < 1e-15
    assert clipped > 10 and limited > 10, "both limits were exercised"


def test_a_kept_allocator_matches_the_least_norm_solution_of_each_force() -> None:
    """The controller sets the allocation up once per plan (PushAllocator): every later force
    gets what solving from scratch gives (lstsq's minimum-norm λ moved along n), preload too."""
    u = np.stack([unit(0.3), unit(2.5), unit(4.4)])
    alloc = PushAllocator(u)
    n = null_vector(u)
    n *= np.sign(n[0])
    rng = np.random.default_rng(15)
    for preload in (0.0, 0.05):
        for _ in range(100):
            f = rng.normal(size=2)
            lam_p = np.linalg.lstsq(u.T, f, rcond=None)[0]
            ref = lam_p + max(float(np.max(-lam_p / n)), 0.0) * n
            if preload:
                ref = ref + max(0.0, float(np.max((preload - ref) / n))) * n
            assert np.abs(alloc(f, preload=preload) - ref).max() < 1e-12
    with pytest.raises(PlanningError, match="do not positively span"):
        PushAllocator(np.stack([unit(0), unit(0.5), unit(1.0)]))
    with pytest.raises(InputError, match="contact plan: the three push directions do not positively span"):
        TargetFinger(0, np.stack([unit(0), unit(0.5), unit(1.0)]), {})


def test_optimal_contacts_are_feasible_and_best_over_all_triples() -> None:
    for a in np.random.default_rng(6).uniform(0, 2 * np.pi, 5):
        d = unit(a)
        plan = optimal_contacts(B, N, d)
        assert positively_spanning(plan.directions)
        assert np.abs(plan.directions.T @ plan.shares - d).max() < 1e-12 and np.all(plan.shares >= 0)
        # A few random feasible triples never do better.
        rng = np.random.default_rng(int(a * 1000))
        for _ in range(50):
            t = np.sort(rng.choice(36, 3, replace=False))
            if positively_spanning(N[t]):
                assert np.sum(allocate(N[t], d) ** 2) >= plan.cost - 1e-12
    with pytest.raises(PlanningError, match="non-zero"):
        optimal_contacts(B, N, np.zeros(2))


def test_line_trajectory_respects_the_speed_limit() -> None:
    tr = LineTrajectory((0.0, 0.0), (0.03, 0.04), speed=0.01)
    assert tr.duration == pytest.approx(5.0)
    p, v = tr.at(2.5)
    assert np.allclose(p, [0.015, 0.02]) and np.linalg.norm(v) == pytest.approx(0.01)
    p, v = tr.at(9.0)
    assert np.allclose(p, [0.03, 0.04]) and np.all(v == 0)


def test_passivity_port_keeps_the_observed_energy_non_negative() -> None:
    rng = np.random.default_rng(8)
    port = PassivityPort(0.01, damping_cap=50.0)
    for _ in range(5000):
        f = port.step(abs(rng.normal()) * 2.0, rng.normal() * 0.05)
        assert f >= 0.0
        assert port.energy >= -1e-12
    observer = PassivityPort(0.01)
    for _ in range(100):
        observer.step(1.0, -0.01, enabled=False)
    assert observer.energy < 0, "an observer alone records active (negative) energy"


SIM = {"dt": 0.002, "finger_mode": "pushing", "n_fingers": 0}


def move(angle: float, distance: float, control: str, **planner: object) -> TargetResult:
    goal = [distance * math.cos(angle), distance * math.sin(angle)]
    return run_target_experiment(SIM, {"goal": goal, **planner}, {"target_control": control})


@pytest.mark.parametrize("control", ["pi", "passivity"])
def test_closed_loop_converges_never_pulls_and_passivity_holds_at_every_step(control: str) -> None:
    """Goal: < 0.5 mm final error for moves of 30 % of the radius in seeded directions."""
    for a in np.random.default_rng(9).uniform(0, 2 * np.pi, 4):
        res = move(a, 0.015, control)
        m = res.metrics
        assert m["target_error_final_m"] < 0.5e-3, f"direction {a:.2f} rad"
        assert m["time_to_1mm_s"] < 5.0
        assert m["max_pull_force_n"] == 0.0, "contact forces checked at every step"
        # Sideways from the straight line: 5–10 mm with the old 0.2 N preload, < 0.3 mm now.
        assert m["path_deviation_max_m"] < 2e-3, f"direction {a:.2f} rad: {m['path_deviation_max_m'] * 1e3:.2f} mm"
        ports = np.concatenate([np.asarray(v) for v in res.trace.ports.values()])
        assert np.all(ports[:, 3] >= 0.0), "every commanded force is a push"
        if control == "passivity":
            assert ports[:, 1].min() >= -1e-9, "every observer energy >= -1e-9 J at every step"
            assert m["min_observer_energy_j"] >= -1e-9
        else:
            assert ports[:, 1].min() < -1e-4, "under PI alone the observers go negative"


def test_each_finger_alone_computes_its_share_of_the_joint_allocation() -> None:
    plan = plan_contacts(B, N, np.zeros(2), np.array([0.01, 0.004]))
    fingers = [TargetFinger(k, plan.directions, {}) for k in range(3)]
    joint = TargetPI(plan.directions, TargetGains())
    rng = np.random.default_rng(10)
    x_prev = np.zeros(2)
    for f in fingers:
        f.update(0.0, x_prev, np.zeros(2), np.zeros(2))
    share_laws(fingers, 0.0)
    for step in range(1, 50):
        x = x_prev + rng.normal(scale=1e-4, size=2)
        x_d, v_d = np.array([0.001 * step, 0.0]), np.array([0.01, 0.0])
        lam = joint.update(x, (x - x_prev) / 0.01, x_d, v_d, 0.01)
        got = [f.update(0.01 * step, x, x_d, v_d) for f in fingers]
        assert np.allclose(got, lam, atol=1e-12), "PI mode: exactly the joint push-only shares"
        share_laws(fingers, 0.01 * step)
        x_prev = x
    assert all(f.frozen_s == 0.0 for f in fingers)
    with pytest.raises(InputError, match="target position"):
        fingers[0].update(1.0, np.array([np.nan, 0.0]), np.zeros(2), np.zeros(2))


def target_samples(n: int, seed: int) -> list[tuple[float, np.ndarray, np.ndarray, np.ndarray]]:
    """(t, x, x_d, v_d) at 100 Hz: the target drifts behind a reference ramping to 10 mm."""
    rng = np.random.default_rng(seed)
    x, out = np.zeros(2), []
    for step in range(n):
        x = x + rng.normal(scale=1e-4, size=2) + np.array([5e-5, 0.0])
        out.append((0.01 * step, x.copy(), np.array([min(0.001 * step, 0.01), 0.0]), np.array([0.01, 0.0])))
    return out


def test_the_others_hold_their_integral_while_a_finger_is_down_and_it_joins_on_theirs() -> None:
    """Finger 1's controller dies at 0.6 s and comes back at 1.0 s from a checkpoint kept at
    0.5 s. Fingers 0 and 2 stop integrating once its law is peer_timeout_s old (their loop is
    open: its finger is held); the respawned one takes their integral before it integrates, and
    the three agree again. Restoring the checkpoint alone would leave it off by what the others
    integrated since (the fault run that flung the target 47 mm)."""
    plan = plan_contacts(B, N, np.zeros(2), np.array([0.01, 0.004]))
    params = {"target_control": "passivity"}
    samples = target_samples(200, 11)
    fingers = [TargetFinger(k, plan.directions, params) for k in range(3)]
    kept: dict = {}
    integral_at: dict[int, np.ndarray] = {}
    for step, sample in enumerate(samples):
        alive = [f for f in fingers if not (60 <= step < 100 and f.index == 1)]
        if step == 100:
            fingers[1] = TargetFinger(1, plan.directions, params)
            fingers[1].restore(kept)
            assert not fingers[1].shared()[1], "a restored finger does not agree yet"
            alive = fingers
        for f in alive:
            f.update(*sample)
        if step % 10 == 0:
            share_laws(alive, sample[0])
        if step == 50:
            kept = fingers[1].state()
        integral_at[step] = fingers[0].law.integral.copy()
    down_from = 50 + 25 + 1  # finger 1's last law was at 0.50 s; 0.25 s later the others hold
    assert np.array_equal(integral_at[down_from], integral_at[99]), "no integration while finger 1 is down"
    assert not np.array_equal(integral_at[down_from - 2], integral_at[down_from]), "integrating until then"
    assert fingers[0].frozen_s == pytest.approx(0.25, abs=0.021) and fingers[2].frozen_s == fingers[0].frozen_s
    assert fingers[1].joined == "peers" and fingers[1].shared()[1]
    stale = np.abs(kept["integral"] - integral_at[99]).max()
    assert stale > 1e-4, f"the checkpoint is {stale:.2e} m·s behind: something to join"
    for f in fingers:
        assert np.allclose(f.law.integral, fingers[0].law.integral, rtol=0, atol=1e-12), "the three agree"
    x, x_d, v_d = samples[-1][1] + 1e-4, *samples[-1][2:]
    forces = [f.update(2.0, x, x_d, v_d) for f in fingers]
    assert len(set(forces)) > 1, "each pushes its own share"
    joint = TargetPI(plan.directions, TargetGains())
    joint.integral = fingers[0].law.integral - (x_d - x) * 0.01
    lam = joint.update(x, np.zeros(2), x_d, v_d, 0.01)
    assert all(f.port.alpha == 0.0 for f in fingers)
    assert np.allclose(forces, lam, atol=1e-9), "the joint law's shares, one finger each"


@pytest.mark.parametrize("late", [0, 3])
def test_fingers_that_drifted_apart_agree_again_even_with_late_laws(late: int) -> None:
    """Finger 2 starts 2e-3 m·s off (a measurement answered by it alone, say). On time, the
    three go to their mean: the reference integral plus a third of the offset. With laws three
    answers late they still agree within 1e-9, on a value between their starting ones (the
    reference fingers hear theirs as late, so both sets hold the same first samples)."""
    plan = plan_contacts(B, N, np.zeros(2), np.array([0.01, 0.004]))
    samples = target_samples(120, 12)
    ref = [TargetFinger(k, plan.directions, {}) for k in range(3)]
    off = [TargetFinger(k, plan.directions, {}) for k in range(3)]
    offset = np.array([2e-3, -1e-3])
    pending: list[tuple[int, float, list]] = []
    for step, sample in enumerate(samples):
        if step == 1:
            off[2].law.integral = off[2].law.integral + offset
        for f in ref + off:
            f.update(*sample)
        pending.append((step + late, sample[0], [f.shared() for f in ref + off]))
        while pending and pending[0][0] <= step:
            _, t, laws = pending.pop(0)
            for group, group_laws in ((ref, laws[:3]), (off, laws[3:])):
                for f in group:
                    for g, (integral, agrees) in zip(group, group_laws, strict=True):
                        if g is not f:
                            f.hear(g.index, t, integral, agrees)
    got = off[0].law.integral - ref[0].law.integral
    for f in off:
        assert np.allclose(f.law.integral, off[0].law.integral, rtol=0, atol=1e-9), "the three agree"
    if late == 0:
        assert np.allclose(got, offset / 3.0, rtol=0, atol=1e-12), "on the mean"
    else:
        share = got / offset
        assert np.allclose(share, share[0], atol=1e-6) and 0.0 < share[0] < 1.0, share


@pytest.mark.parametrize("rate_hz", [15.0, 25.0])
def test_laws_go_by_measurement_time_so_slow_answers_never_hold_the_integral(rate_hz: float) -> None:
    """A controller that answers slower than its 100 Hz (a loaded host) still sends its law
    every peer_timeout_s / 2.5 of measurement time. Sent every tenth answer instead, at 25 Hz
    they came every 0.4 s, beyond the 0.25 s timeout: in the target_point scenario the integral
    was held 3.2 s of 8.3 (5.7 s at 15 Hz) and the PI observers' least energy rose from −2.2e-4
    to −1.6e-4 J (−9e-5 J at 15 Hz)."""
    f = TargetFinger(0, plan_contacts(B, N, np.zeros(2), np.array([0.01, 0.004])).directions, {})
    assert f.law_period_s == pytest.approx(0.1)
    sent = [t for t in np.arange(0.0, 2.0, 0.01) if f.law_due(float(t))]
    assert np.allclose(np.diff(sent), 0.1, atol=1e-9), "every 0.1 s of measurement time at 100 Hz"
    fast = move(0.0, 0.015, "pi").metrics
    slow = run_target_experiment(SIM, {"goal": [0.015, 0.0]}, {"target_control": "pi", "control_rate_hz": rate_hz})
    assert slow.integral_held_s == (0.0, 0.0, 0.0), "laws always within the peers' timeout"
    m = slow.metrics
    assert m["target_error_final_m"] < 0.1e-3
    assert m["min_observer_energy_j"] < 0.85 * fast["min_observer_energy_j"] < 0, (
        f"least observer energy {m['min_observer_energy_j']:.3g} J at {rate_hz:g} Hz vs "
        f"{fast['min_observer_energy_j']:.3g} J at 100 Hz")


def test_a_target_finger_refuses_malformed_laws() -> None:
    f = TargetFinger(1, plan_contacts(B, N, np.zeros(2), np.array([0.01, 0.004])).directions, {})
    with pytest.raises(InputError, match="the other two"):
        f.hear(1, 0.0, np.zeros(2), True)
    with pytest.raises(InputError, match="the other two"):
        f.hear(3, 0.0, np.zeros(2), True)
    with pytest.raises(InputError, match="2 finite numbers"):
        f.hear(0, 0.0, np.array([np.nan, 0.0]), True)
    with pytest.raises(InputError, match="2 finite numbers"):
        f.hear(0, 0.0, np.zeros(3), True)
    with pytest.raises(InputError, match="beyond the integral limit"):
        f.hear(0, 0.0, np.array([0.2, 0.0]), True)  # 10 N of integral term, the limit is 5 N
    f.hear(0, 1.0, np.full(2, 0.05), True)
    f.hear(0, 0.5, np.zeros(2), True)  # out of order: dropped
    assert f.peers[0][0] == 1.0 and np.array_equal(f.peers[0][1], np.full(2, 0.05))


def test_plan_contacts_refuses_bad_goals() -> None:
    with pytest.raises(ConfigError, match="goal must be"):
        plan_contacts(B, N, np.zeros(2), np.array([np.nan, 0.0]))
    with pytest.raises(PlanningError, match="already is"):
        plan_contacts(B, N, np.zeros(2), np.zeros(2))
    with pytest.raises(PlanningError, match="outside the object"):
        plan_contacts(B, N, np.zeros(2), np.array([0.2, 0.0]))
    assert plan_contacts(B, N, np.zeros(2), np.array([0.045, 0.0])).cost > 0
    with pytest.raises(ConfigError, match="finger_mode: pushing"):
        run_target_experiment({"dt": 0.002}, {}, {})


def test_metrics_time_to_1mm_counts_the_last_entry_and_trace_round_trips(tmp_path: Path) -> None:
    m = TargetMetrics(goal=np.zeros(2), t0=1.0)
    for t, x in [(1.0, 5e-3), (2.0, 0.5e-3), (2.5, 2e-3), (3.0, 0.9e-3), (4.0, 0.1e-3)]:
        m.observe_target(t, np.array([x, 0.0]))
    m.observe_port(-0.5, 2.0)
    m.observe_port(0.1, 1.0)
    m.observe_contacts(np.array([0.3, -0.02, 0.0]))
    s = m.summary()
    assert s["time_to_1mm_s"] == pytest.approx(2.0) and s["target_error_final_m"] == pytest.approx(1e-4)
    assert s["min_observer_energy_j"] == -0.5 and s["peak_finger_force_n"] == 2.0
    assert s["max_pull_force_n"] == pytest.approx(0.02)
    res = move(0.5, 0.005, "pi", task_duration_s=0.5)
    path = res.trace.save(tmp_path / "t.npz")
    back = TargetTrace.load(path)
    assert np.array_equal(np.asarray(back.target), np.asarray(res.trace.target))
    assert np.array_equal(np.asarray(back.ports[2]), np.asarray(res.trace.ports[2]))
    assert np.array_equal(back.contacts, res.trace.contacts) and back.label == "target"


def test_path_deviation_is_the_largest_sideways_distance_since_the_motion_began() -> None:
    m = TargetMetrics(goal=np.array([0.01, 0.0]), t0=1.0, start=np.zeros(2))
    path = [(0.5, (0.0, 4e-3)),          # before the motion: the preload's squeeze is not the path
            (1.0, (0.002, 1e-3)), (1.5, (0.005, -2.5e-3)), (2.0, (0.009, 0.5e-3)),
            (2.5, (0.013, 0.0)), (3.0, (0.0101, 1e-4))]   # 3 mm past the goal, then back
    for t, x in path:
        m.observe_target(t, np.array(x))
    s = m.summary()
    assert s["path_deviation_max_m"] == pytest.approx(2.5e-3) and s["overshoot_max_m"] == pytest.approx(3e-3)
    back = TargetMetrics.from_state(m.state())
    assert (back.path_deviation, back.overshoot) == (m.path_deviation, m.overshoot)
    assert np.array_equal(back.start, m.start)
    sideways, beyond = line_offsets(np.array([0.0, 0.01]), np.array([0.0, 0.0]), np.array([0.01, 0.01]))
    assert sideways == pytest.approx(0.01 / math.sqrt(2)) and beyond == 0.0
    assert line_offsets(np.array([0.0, 2.0]), np.zeros(2), np.zeros(2)) == (2.0, 0.0)
    assert "path_deviation_max_m" not in TargetMetrics(goal=np.zeros(2)).summary()
    res = move(0.5, 0.005, "pi", task_duration_s=0.5)
    assert 0.0 <= res.metrics["path_deviation_max_m"] < 0.02, "experiment mode reports it"


def test_placing_fingers_continues_the_object_state_and_time() -> None:
    sim = build_simulator({"finger_mode": "pushing", "n_fingers": 0, "dt": 0.002})
    sim.state.xv[0, :] += 1e-3  # a displaced object
    sim.step(10)
    placed = replace_fingers(sim, {"finger_mode": "pushing", "dt": 0.002}, [0, 12, 24])
    assert placed.t == sim.t and placed.nf == 3
    assert np.array_equal(placed.positions(), sim.positions())
    assert np.allclose(placed.finger_positions(), sim.boundary()[[0, 12, 24]])
    placed.step(50)  # held where placed: no push, no pull
    assert np.abs(placed.contact_forces()).max() < 1e-2
    with pytest.raises(ConfigError, match="distinct"):
        replace_fingers(sim, {"finger_mode": "pushing"}, [3, 3, 4])


def test_a_target_finger_does_not_integrate_across_a_gap_in_its_measurements() -> None:
    u = np.array([[1.0, 0.0], [-0.5, 0.866], [-0.5, -0.866]])
    a, b = TargetFinger(0, u, {}), TargetFinger(0, u, {})
    x_d, v_d = np.array([0.002, 0.0]), np.zeros(2)
    for k in range(20):
        t = 0.01 * k
        fa, fb = a.update(t, np.zeros(2), x_d, v_d), b.update(t, np.zeros(2), x_d, v_d)
        echo_peers(a, t)
        echo_peers(b, t)
    assert fa == fb and np.abs(a.law.integral).max() > 0
    echo_peers(a, 2.2)
    # a's measurements stop for 2 s (its simulator restarted); b's go on at the same error
    assert a.update(2.2, np.zeros(2), x_d, v_d) == fa and a.gaps == 1, "the gap is not one 2 s step"
    f_next = a.update(2.21, np.zeros(2), x_d, v_d)
    assert f_next == pytest.approx(b.update(0.2, np.zeros(2), x_d, v_d), rel=1e-9), "then on as before"


def test_a_target_fingers_gains_set_while_running_take_effect() -> None:
    """What the target finger_controller's live parameters call: a new kp changes the next push."""
    plan = plan_contacts(B, N, np.zeros(2), np.array([0.01, 0.004]))
    samples = target_samples(3, 5)
    pushes = []
    for kp in (25.0, 50.0):
        f = TargetFinger(0, plan.directions, {"target_ki": 0.0, "preload": 0.0})
        for sample in samples[:2]:
            echo_peers(f, sample[0])
            f.update(*sample)
        if kp != 25.0:
            f.set_gains(kp=kp)
        echo_peers(f, samples[2][0])
        pushes.append(f.update(*samples[2]))
    assert pushes[0] > 0 and pushes[1] == pytest.approx(2.0 * pushes[0], rel=1e-9)
