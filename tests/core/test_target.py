"""Target-point core (SPEC §3): feasibility, push-only allocation, optimal contacts and the
passivity property. (Closed-loop accuracy goals are not met yet: see issue notes.)"""

from __future__ import annotations

import math

import numpy as np
import pytest

from pliant_core.deformable import disc_mesh
from pliant_core.errors import PlanningError
from pliant_core.target.contacts import allocate, null_vector, optimal_contacts, positively_spanning
from pliant_core.target.control import LineTrajectory, PassivityPort
from pliant_core.target.experiment import run_target_experiment

MESH = disc_mesh(0.05, 36)
B, N = MESH.boundary, MESH.inward_normals()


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


@pytest.mark.parametrize("passivity", [False, True])
def test_closed_loop_never_pulls_and_passivity_holds_at_every_step(passivity: bool) -> None:
    rng = np.random.default_rng(9)
    for a in rng.uniform(0, 2 * np.pi, 2):
        res = run_target_experiment({"dt": 0.002}, (0.012 * math.cos(a), 0.012 * math.sin(a)),
                                    passivity=passivity, duration_s=3.0)
        assert res.metrics["max_pull_force_n"] == 0.0
        assert np.all(np.asarray(res.forces) >= 0.0)
        energies = np.asarray(res.energies)
        if passivity:
            assert energies.min() >= -1e-9, "every observer energy >= -1e-9 J at every step"
        else:
            assert energies.min() < -1e-6, "under PI alone the observers go negative"
