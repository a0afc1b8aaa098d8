"""Needle core: kinematics against the SE(3) exponential, controllability, the EKF's
Jacobian, gating, drop-outs, consistency and noise adaptation, the steering law's stop criteria, the curvature
fit, the actuator's limits and the tracker model."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from pliant_core.errors import ConfigError, InputError
from pliant_core.needle.control import NeedleSteering, StageHistory, SteeringConfig, fit_curvature, stop_distance
from pliant_core.needle.devices import Actuator, ActuatorLimits, TrackerConfig, TrackerSim, new_sample_instant
from pliant_core.needle.ekf import EkfConfig, NeedleEKF, nees, pose_error
from pliant_core.needle.kinematics import (
    jacobian,
    lie_algebra_rank,
    pose_from_q,
    q_from_pose,
    qdot,
    skew,
    so3_exp,
    so3_log,
    step_pose,
)
from pliant_core.needle.task import TruthHistory, feasible_target, run_needle_experiment

RNG = np.random.default_rng(21)


def test_coordinate_ode_agrees_with_the_se3_exponential() -> None:
    for _ in range(3):
        q0 = np.concatenate([RNG.normal(scale=0.01, size=3), RNG.uniform(-0.6, 0.6, 3)])
        u1, u2, k = 0.005, float(RNG.uniform(-2, 2)), float(RNG.uniform(2, 20))
        g = pose_from_q(q0)
        for _ in range(50):
            g = step_pose(g, u1, u2, k, 0.05)
        sol = solve_ivp(lambda _t, q, u1=u1, u2=u2, k=k: qdot(q, u1, u2, k), (0.0, 2.5), q0, method="DOP853",
                        rtol=1e-13, atol=1e-15)
        assert np.abs(pose_from_q(sol.y[:, -1]) - g).max() < 1e-9
        assert np.abs(pose_from_q(q_from_pose(g)) - g).max() < 1e-12


def test_lie_algebra_rank_condition() -> None:
    assert lie_algebra_rank(10.0) == 6
    assert lie_algebra_rank(0.0) == 2


def test_jacobian_matches_finite_differences() -> None:
    for _ in range(5):
        q = np.concatenate([RNG.normal(size=3), RNG.uniform(-1.2, 1.2, 3)])
        u1, u2, k = float(RNG.uniform(0, 0.01)), float(RNG.normal()), float(RNG.uniform(1, 20))
        e = 1e-7
        fd = np.array([(qdot(q + e * d, u1, u2, k) - qdot(q - e * d, u1, u2, k)) / (2 * e) for d in np.eye(6)]).T
        assert np.abs(jacobian(q, u1, u2, k) - fd).max() < 1e-8


def test_ekf_checks_shapes_gates_outliers_and_predicts_through_dropouts() -> None:
    with pytest.raises(ConfigError, match="6 × 6"):
        NeedleEKF(np.zeros(6), np.eye(5))
    with pytest.raises(ConfigError, match="6 finite"):
        NeedleEKF(np.full(6, np.nan), np.eye(6))
    with pytest.raises(ConfigError, match="sigma"):
        EkfConfig(sigma=0.0)
    f = NeedleEKF(np.zeros(6), np.eye(6) * 1e-6, EkfConfig(kappa=10.0))
    f.predict(0.025, 0.005, 0.0)
    assert f.update(f.q[:3] + 1e-4).accepted
    assert not f.update(f.q[:3] + np.array([0.01, 0.0, 0.0])).accepted, "a 20σ outlier is gated"
    assert f.rejected == 1
    before = np.trace(f.P[:3, :3])
    for _ in range(40):  # one second of drop-out: prediction only
        f.predict(0.025, 0.005, 0.0)
    assert np.trace(f.P[:3, :3]) > before
    assert np.allclose(f.P, f.P.T) and np.linalg.eigvalsh(f.P).min() > 0
    with pytest.raises(InputError, match="3 finite"):
        f.update(np.array([np.nan, 0.0, 0.0]))
    with pytest.raises(InputError, match="dt"):
        f.predict(-1.0, 0.0, 0.0)


def insert_and_track(f: NeedleEKF, sigma: Callable[[float], float], seconds: float, seed: int = 5,
                     outliers: Callable[[float], bool] = lambda _t: False, g0: np.ndarray | None = None,
                     ) -> tuple[list[float], list[float], list[float]]:
    """A straight-and-rotating insertion (5 mm/s, 40 Hz tracker) from pose ``g0`` (default: the
    identity, where ``f`` must start too) into filter ``f``; the tracker's noise per axis at time
    t is ``sigma(t)``; where ``outliers(t)``, a sample 5 cm off. Returns the times, σ̂ after each
    sample, and the NEES of each estimate."""
    rng = np.random.default_rng(seed)
    g, dt = (np.eye(4) if g0 is None else g0.copy()), 0.025
    times, sig, ne = [], [], []
    for k in range(round(seconds / dt)):
        t = (k + 1) * dt
        u2 = 2.0 if (k // 40) % 2 else 0.0
        g = step_pose(g, 0.005, u2, 10.0, dt)
        f.predict(dt, 0.005, u2)
        z = g[:3, 3] + (np.array([0.05, 0.0, 0.0]) if outliers(t) else rng.normal(scale=sigma(t), size=3))
        f.update(z)
        times.append(t)
        sig.append(f.sigma)
        ne.append(nees(g, f.g, f.P))
    return times, sig, ne


def test_the_noise_estimate_follows_a_step_of_the_tracker_noise_within_2_s() -> None:
    f = NeedleEKF(np.zeros(6), np.diag([1e-8] * 3 + [1e-4] * 3), EkfConfig(kappa=10.0, sigma=0.5e-3))
    times, sig, _ = insert_and_track(f, lambda t: 0.4e-3 if t < 10 or t >= 20 else 1.0e-3, 30.0)
    t, s = np.array(times), np.array(sig)
    for lo, hi, true in ((2.0, 10.0, 0.4e-3), (12.0, 20.0, 1.0e-3), (22.0, 30.0, 0.4e-3)):
        w = s[(t >= lo) & (t < hi)]   # from 2 s after each change
        assert abs(np.mean(w) / true - 1) < 0.1, f"σ̂ {np.mean(w) * 1e3:.3f} mm in [{lo}, {hi}) s, true {true * 1e3}"
        assert np.all(np.abs(w / true - 1) < 0.3), f"σ̂ {w.min() * 1e3:.3f}–{w.max() * 1e3:.3f} mm, true {true * 1e3}"
    assert f.rejected <= 3, "genuine poses are not gated out while the noise grows"
    fixed = NeedleEKF(np.zeros(6), np.diag([1e-8] * 3 + [1e-4] * 3),
                      EkfConfig(kappa=10.0, sigma=0.5e-3, adaptive_noise=False))
    _, sig_fixed, _ = insert_and_track(fixed, lambda t: 0.4e-3 if t < 10 or t >= 20 else 1.0e-3, 30.0)
    assert set(sig_fixed) == {0.5e-3} and fixed.rejected > 10, "the fixed filter keeps its σ and gates genuine poses"


@pytest.mark.parametrize("true_sigma", [0.3e-3, 0.8e-3, 1.2e-3])
def test_an_adapted_filter_stays_consistent_when_the_tracker_noise_is_not_the_assumed_one(true_sigma: float) -> None:
    """Filter told 0.5 mm and a curvature 20 % low (as the needle scenario): mean NEES of the 6
    states inside [3, 9] and at most 1 % of the 800 genuine poses gated out. The fixed filter on
    the same data: 10.4 with 18 gated out at 0.8 mm, 24 with 250 at 1.2 mm."""
    def run(adaptive: bool) -> tuple[float, int]:
        f = NeedleEKF(np.zeros(6), np.diag([1e-8] * 3 + [1e-4] * 3),
                      EkfConfig(kappa=8.0, sigma=0.5e-3, adaptive_noise=adaptive))
        _, _, ne = insert_and_track(f, lambda _t: true_sigma, 20.0, seed=7)
        return float(np.mean(ne[80:])), f.rejected
    nees_adapted, rejected = run(True)
    assert 3.0 < nees_adapted < 9.0, f"adapted NEES {nees_adapted:.2f}"
    assert rejected <= 8, f"{rejected} of 800 genuine poses gated out"
    if true_sigma > 1e-3:
        nees_fixed, rejected_fixed = run(False)
        assert nees_fixed > 12.0 and rejected_fixed > 80, "without adaptation the filter is overconfident"


def test_the_noise_estimate_learns_nothing_from_outliers_and_stays_in_its_bounds() -> None:
    cfg = EkfConfig(kappa=10.0, sigma=0.5e-3, sigma_min=0.2e-3, sigma_max=2e-3)
    f = NeedleEKF(np.zeros(6), np.diag([1e-8] * 3 + [1e-4] * 3), cfg)
    _, sig, _ = insert_and_track(f, lambda _t: 0.5e-3, 6.0, outliers=lambda t: 3.0 <= t < 3.2)
    # Samples 119–126 (t = 3.0 … 3.175 s) are the outliers.
    assert sig[118] == sig[126] and sig[127] != sig[126], "eight 5 cm outliers left σ̂ where it was"
    assert f.rejected == 8
    f2 = NeedleEKF(np.zeros(6), np.diag([1e-8] * 3 + [1e-4] * 3), cfg)
    _, sig, _ = insert_and_track(f2, lambda _t: 0.02e-3, 4.0)
    assert sig[-1] == cfg.sigma_min, "a near-perfect tracker: σ̂ at its floor"
    f3 = NeedleEKF(np.zeros(6), np.diag([1e-8] * 3 + [1e-4] * 3), cfg)
    _, sig, _ = insert_and_track(f3, lambda _t: 4e-3, 8.0)
    assert max(sig) <= cfg.sigma_max and sig[-1] > 0.9 * cfg.sigma_max, "a noisier tracker: σ̂ at its cap"
    with pytest.raises(ConfigError, match="sigma_min, sigma_max"):
        EkfConfig(sigma=5e-3, sigma_max=3e-3)
    EkfConfig(sigma=5e-3, sigma_max=3e-3, adaptive_noise=False)  # the bounds only bind an adapted σ


@pytest.mark.parametrize("seed", [5, 6, 7])
def test_a_re_initialised_filter_keeps_its_noise_estimate_and_stays_consistent(seed: int) -> None:
    """A filter started 30 mm from the tip (as a respawned EKF) re-initialises once, with a
    position std of 2 mm ≫ the 0.5 mm tracker noise. Its first samples are then mostly the
    filter's own uncertainty: unweighted, they drove σ̂ to its 0.05 mm floor at once, and the
    overconfident filter gated out genuine poses (20–31), re-initialised again (seeds 5, 7) and
    ran at a mean NEES of 13–39 (a graph run ended 1.09 mm from the target, NEES 84)."""
    f = NeedleEKF(np.zeros(6), np.diag([0.5e-3**2] * 3 + [0.02**2] * 3), EkfConfig(kappa=10.0, sigma=0.5e-3))
    g0 = np.eye(4)
    g0[:3, 3] = [0.004, -0.003, 0.03]
    _, sig, ne = insert_and_track(f, lambda _t: 0.5e-3, 10.0, seed=seed, g0=g0)
    assert f.reinitialized == 1 and f.rejected == 10, "re-initialised once, on the 10th gated-out pose"
    assert min(sig[10:]) > 0.35e-3, f"σ̂ fell to {min(sig[10:]) * 1e3:.3f} mm after the re-initialisation (true 0.5)"
    assert abs(sig[-1] / 0.5e-3 - 1) < 0.1
    assert 1.0 < float(np.mean(ne[40:])) < 9.0, f"mean NEES {np.mean(ne[40:]):.2f} from 1 s on (6 states)"


def test_the_filter_tracks_a_needle_heading_through_the_euler_singularity() -> None:
    """β = ±π/2 (heading along world x) locks the angle coordinates; the filter works on the pose,
    so a needle there is tracked as well as one heading along z (the same insertion turned by
    90°; before, the filter refused it: "EKF state reached the β = ±π/2 singularity")."""
    out = {}
    for name, q0 in (("along z", [0, 0, 0, 0, 0, 0]), ("at beta = pi/2", [0, 0, 0, 0, math.pi / 2, 0]),
                     ("at beta = -pi/2", [0, 0, 0, 0.7, -math.pi / 2, 0.4])):
        g0 = pose_from_q(np.array(q0, dtype=float))
        f = NeedleEKF(None, np.diag([1e-8] * 3 + [1e-4] * 3), EkfConfig(kappa=8.0, sigma=0.5e-3), g0=g0)
        _, _, ne = insert_and_track(f, lambda _t: 0.5e-3, 20.0, seed=7, g0=g0)
        out[name] = (float(np.mean(ne[80:])), f.rejected)
        assert abs(abs(f.q[4]) - math.pi / 2) < 0.5 or name == "along z"
    base = out["along z"][0]
    for mean_nees, rejected in out.values():
        assert 3.0 < mean_nees < 9.0 and abs(mean_nees / base - 1) < 0.25, out
        assert rejected <= 2, out


def test_a_needle_entering_along_world_x_is_steered_to_its_target_as_one_along_z() -> None:
    """Closed loop from an entry at β = π/2 (the Euler singularity) to the default target turned
    with it: reached as accurately as from the default entry (0.16 vs 0.10 mm here)."""
    out = {}
    for name, ori in (("along z", [0.0, 0.0, 0.0]), ("along x", [0.0, math.pi / 2, 0.0])):
        R = pose_from_q(np.array([0.0, 0.0, 0.0, *ori]))[:3, :3]
        entry = {"entry_position": [0.0, 0.0, 0.0], "entry_orientation": ori}
        res = run_needle_experiment(entry, {"seed": 3}, {**entry, "curvature": 8.0}, {"curvature": 8.0},
                                    {"target": (R @ np.array([0.006, -0.008, 0.08])).tolist()})
        assert res.stop == "reached", (name, res.message)
        out[name] = res.metrics
    for name, m in out.items():
        assert m["tip_error_m"] < 0.5e-3 and m["ekf_position_rmse_m"] < 0.3e-3, (name, m)
        assert 2.0 < m["nees_mean"] < 9.0, (name, m["nees_mean"])


def test_pose_error_and_so3_log_invert_the_exponential() -> None:
    rng = np.random.default_rng(4)
    for _ in range(50):
        w = rng.normal(size=3)
        w *= rng.uniform(0, math.pi - 1e-3) / np.linalg.norm(w)
        assert np.abs(so3_log(so3_exp(w)) - w).max() < 1e-9
    w = np.array([0.0, 0.0, math.pi - 1e-6])
    assert np.abs(so3_log(so3_exp(w)) - w).max() < 1e-5, "near π the axis comes from R + I"
    g = pose_from_q(np.array([0.01, 0.02, 0.03, 0.3, 1.2, -0.5]))
    d = np.array([1e-3, -2e-3, 5e-4, 0.02, -0.01, 0.03])
    g_true = g.copy()
    g_true[:3, 3] += d[:3]
    g_true[:3, :3] = so3_exp(d[3:]) @ g[:3, :3]
    assert np.abs(pose_error(g_true, g) - d).max() < 1e-12
    P = np.diag([1e-6] * 3 + [1e-4] * 3)
    assert abs(nees(g_true, g, P) - float(d @ np.linalg.solve(P, d))) < 1e-9


def test_the_error_covariance_moves_as_the_pose_does() -> None:
    """The prediction's Φ against finite differences of the exact motion: a small error (δp,
    δθ) on the start pose becomes δp − [Δp]× δθ, δθ after the step."""
    g0 = pose_from_q(np.array([0.0, 0.0, 0.0, 0.4, 0.9, -0.3]))
    f = NeedleEKF(None, np.eye(6) * 1e-12, EkfConfig(kappa=10.0, q_position=1e-9, q_angle=1e-9,
                                                      adaptive_noise=False), g0=g0)
    f.predict(0.5, 0.005, 1.5)
    g1 = f.g
    for k in range(6):
        d = np.zeros(6)
        d[k] = 1e-7
        gp = g0.copy()
        gp[:3, 3] += d[:3]
        gp[:3, :3] = so3_exp(d[3:]) @ g0[:3, :3]
        for _ in range(20):
            gp = step_pose(gp, 0.005, 1.5, 10.0, 0.025)
        moved = pose_error(gp, g1)
        Phi = np.eye(6)
        Phi[:3, 3:] = -skew(g1[:3, 3] - g0[:3, 3])
        assert np.abs(moved - Phi @ d).max() < 1e-11


def test_covariance_guard_restores_a_symmetric_positive_definite_bounded_matrix() -> None:
    f = NeedleEKF(np.zeros(6), np.eye(6) * 1e-6)
    bad = np.eye(6) * 1e-6
    bad[0, 1] = 5e-6  # not symmetric, not positive definite
    bad[5, 5] = 1e3   # beyond p_max
    P = f._guard(bad)
    w = np.linalg.eigvalsh(P)
    assert np.allclose(P, P.T) and w.min() >= f.cfg.p_min * 0.999 and w.max() <= f.cfg.p_max * 1.001


def test_curvature_fit_in_a_tilted_plane() -> None:
    s = np.linspace(0.0, 0.08, 60)
    r = 0.1
    local = np.stack([r * np.sin(s / r), r * (1 - np.cos(s / r)), np.zeros_like(s)], axis=1)
    R = pose_from_q(np.array([0, 0, 0, 0.4, -0.3, 1.1]))[:3, :3]
    pts = local @ R.T + np.array([0.01, 0.02, 0.03])
    k, normal = fit_curvature(pts)
    assert k == pytest.approx(10.0, rel=1e-9)
    assert abs(abs(normal @ R[:, 2]) - 1.0) < 1e-9
    noisy = pts + np.random.default_rng(3).normal(scale=1e-4, size=pts.shape)
    assert fit_curvature(noisy)[0] == pytest.approx(10.0, rel=0.05)
    with pytest.raises(InputError):
        fit_curvature(pts[:2])


def steer_to(target: np.ndarray, kappa_true: float, kappa_hat: float) -> tuple[str, float, NeedleSteering]:
    g = np.eye(4)
    ctrl = NeedleSteering(SteeringConfig(kappa=kappa_hat))
    ds = 0.0
    for _ in range(100000):
        cmd = ctrl.update(g, target, ds)
        if cmd.stop:
            return cmd.stop, float(np.linalg.norm(g[:3, 3] - target)), ctrl
        g2 = step_pose(g, cmd.u1, cmd.u2, kappa_true, 0.01)
        ds, g = float(np.linalg.norm(g2[:3, 3] - g[:3, 3])), g2
    raise AssertionError("no stop")


def test_steering_reaches_targets_despite_curvature_error_and_stops_otherwise() -> None:
    rng = np.random.default_rng(5)
    for sign in (-1, 1):
        t = feasible_target(rng, 8.0)
        stop, err, ctrl = steer_to(t, 10.0, 10.0 * (1 + 0.2 * sign))
        assert stop == "reached" and err < 0.3e-3
        assert ctrl.saturations > 0, "bevel flips pass the singularity: saturated and counted"
    assert steer_to(np.array([0.04, 0.0, 0.02]), 10.0, 10.0)[0] == "unreachable", "too far to the side"
    assert steer_to(np.array([0.0, 0.0, -0.02]), 10.0, 10.0)[0] == "unreachable", "behind the tip"
    assert steer_to(np.array([0.0, 0.001, 0.3]), 10.0, 10.0)[0] == "max_depth"
    with pytest.raises(InputError, match="target"):
        NeedleSteering().update(np.eye(4), np.array([np.nan, 0.0, 0.05]))


def test_stage_history_carries_a_pose_over_the_motion_since_its_capture() -> None:
    # A tip inserted and turned at changing speeds; joint positions every 10 ms, as the actuator publishes.
    kappa, dt = 8.0, 0.01
    g = pose_from_q(np.array([0.001, -0.002, 0.03, 0.1, -0.2, 0.3]))
    hist = StageHistory(horizon_s=0.5)
    s = th = 0.0
    poses = {}
    for k in range(60):
        t = k * dt
        hist.add(t, s, th)
        poses[k] = g
        u1, u2 = 0.005 * (1 + 0.5 * math.sin(k / 7)), 3.0 * math.cos(k / 5)
        g = step_pose(g, u1, u2, kappa, dt)
        s, th = s + u1 * dt, th + u2 * dt
    newest = poses[59]
    assert np.allclose(hist.propagate(poses[50], 0.50, kappa), newest, atol=1e-12), "exact per interval"
    # Between two samples the joint positions are interpolated: the pose captured half-way.
    half = step_pose(poses[55], 0.005 * (1 + 0.5 * math.sin(55 / 7)), 3.0 * math.cos(55 / 5), kappa, dt / 2)
    assert np.allclose(hist.propagate(half, 0.555, kappa), newest, atol=1e-12)
    assert np.array_equal(hist.propagate(poses[5], 0.05, kappa), poses[5]), "older than the horizon: unchanged"
    assert np.array_equal(hist.propagate(newest, 0.7, kappa), newest), "ahead of the history: unchanged"
    assert not hist.add(0.3, 0.0, 0.0) and not hist.add(0.9, math.nan, 0.0), "late or garbage samples ignored"
    assert hist.newest == pytest.approx(0.59)
    with pytest.raises(ConfigError, match="horizon_s"):
        StageHistory(horizon_s=0.0)


def test_steering_stops_its_stop_distance_before_the_target_plane() -> None:
    # 5 mm/s braking at 0.05 m/s² takes 0.25 mm, 20 ms of latency 0.1 mm more.
    assert stop_distance(0.005, 0.05, 0.02) == pytest.approx(0.35e-3)
    with pytest.raises(ConfigError, match="braking_accel"):
        stop_distance(0.005, 0.0, 0.02)
    with pytest.raises(ConfigError, match="stop_distance"):
        SteeringConfig(stop_distance=-1e-3)
    target = np.array([0.0, -0.002, 0.05])
    ctrl = NeedleSteering(SteeringConfig(kappa=10.0, stop_distance=0.35e-3))
    g, ahead = np.eye(4), math.inf
    for _ in range(100000):
        cmd = ctrl.update(g, target)
        if cmd.stop:
            break
        ahead = float((target - g[:3, 3]) @ g[:3, 2])
        g = step_pose(g, cmd.u1, cmd.u2, 10.0, 0.002)
    assert cmd.stop == "reached" and "before it" in cmd.message
    stopped_at = float((target - g[:3, 3]) @ g[:3, 2])
    assert 0.34e-3 < stopped_at <= 0.35e-3 < ahead, "the first pose within the stop distance ends the insertion"


def test_actuator_enforces_limits_timeout_and_estop() -> None:
    lim = ActuatorLimits(travel=0.01, max_speed=0.01, max_accel=0.05, command_timeout_s=0.2)
    a = Actuator(lim)
    a.set_command(0.05, 30.0, 0.0)  # within 10x the limits: a saturated controller, clamped
    assert a.command == (0.01, lim.max_rotation_speed) and a.clamped == 1
    for bad in ((0.5, 0.0), (-1e300, 0.0), (0.0, 100.0), (0.0, -1e300)):  # beyond: garbage, refused
        a.set_command(0.005, 1.0, 0.0)
        with pytest.raises(InputError, match=r"beyond 10x the speed limits \(insertion \|u\| <= 0.1 m/s"):
            a.set_command(*bad, 0.0)
        assert a.command == (0.0, 0.0), "the axes stop on a refused command"
    assert a.rejected == 4 and a.clamped == 1
    a.set_command(0.05, 30.0, 0.0)
    v, _ = a.step(0.01, 0.0)
    assert v <= 0.05 * 0.01, "acceleration limited"
    t = 0.0
    for _ in range(300):  # drive into the travel limit
        a.set_command(0.01, 0.0, t)
        a.step(0.01, t)
        t += 0.01
    assert a.position == pytest.approx(0.01) and a.status == "travel limit"
    b = Actuator(lim)
    b.set_command(0.01, 1.0, 0.0)
    for k in range(100):
        b.step(0.01, k * 0.01)
    assert b.speed == 0.0 and b.rotation_speed == 0.0 and b.status == "timeout"
    with pytest.raises(InputError, match="finite"):
        b.set_command(math.nan, 0.0, 1.0)
    b.estop()
    with pytest.raises(InputError, match="e-stopped"):
        b.set_command(0.001, 0.0, 1.0)
    assert b.step(0.01, 1.0) == (0.0, 0.0)
    b.reset_estop()
    b.set_command(0.001, 0.0, 1.0)


def test_tracker_noise_dropouts_and_volume() -> None:
    trk = TrackerSim(TrackerConfig(sigma=1e-3, dropout_probability=0.05, dropout_mean_samples=3.0),
                     np.random.default_rng(8))
    g = np.eye(4)
    samples = [trk.sample(g) for _ in range(4000)]
    seen = np.array([s.position for s in samples if s.visible])
    lost = sum(not s.visible for s in samples)
    assert 0.05 < lost / len(samples) < 0.3
    assert np.std(seen, axis=0) == pytest.approx([1e-3] * 3, rel=0.1)
    assert [s.frame for s in samples[:3]] == [1, 2, 3]
    far = np.eye(4)
    far[:3, 3] = [1.0, 0.0, 0.0]
    out = trk.sample(far)
    assert not out.visible and out.reason == "out_of_volume" and np.all(np.isnan(out.position))


def test_closed_loop_insertion_beats_open_loop_and_the_ekf_is_consistent() -> None:
    rng = np.random.default_rng(2)
    errors, open_loop, nees = [], [], []
    for seed in range(4):
        kh = 10.0 * (1 + rng.choice([-0.2, 0.2]))
        target = feasible_target(rng, min(10.0, kh)).tolist()
        args = ({"true_curvature": 10.0}, {"seed": seed}, {"curvature": kh}, {"curvature": kh}, {"target": target})
        res = run_needle_experiment(*args)
        assert res.stop == "reached"
        errors.append(res.metrics["tip_error_m"])
        nees.append(res.metrics["nees_mean"])
        assert res.metrics["ekf_position_rmse_m"] < 0.3e-3
        # Without feedback: the nominal plan (the same controller on the nominal model) played open loop.
        plan = run_needle_experiment({"true_curvature": kh}, {"seed": seed, "sigma": 0.0, "dropout_probability": 0.0},
                                     {"curvature": kh}, {"curvature": kh}, {"target": target})
        blind = run_needle_experiment(*args, feedback=False, replay=plan.inputs)
        open_loop.append(blind.metrics["tip_error_m"])
    assert np.median(errors) < 1e-3 and max(errors) < 2e-3
    assert np.median(open_loop) > 3 * np.median(errors), "feedback matters"
    assert 2.0 < np.mean(nees) < 12.0


def test_experiment_mode_feeds_the_filter_as_the_node_does_and_stops_when_it_is_not_seen() -> None:
    """The experiment drives the same EkfSequencer as needle_ekf: once the tip leaves the
    tracker's volume (40 mm deep) its estimates are withheld and the controller stops the
    needle, instead of inserting on to the 80 mm target on predictions alone."""
    res = run_needle_experiment({}, {"volume_max": [0.25, 0.25, 0.04]}, {}, {"max_insertion": 0.1}, {})
    assert res.stop == "time_limit" and "tip estimate is" in res.message and "needle stopped" in res.message
    assert 0.035 < res.metrics["insertion_length_m"] < 0.05, res.metrics["insertion_length_m"]
    seen = run_needle_experiment({}, {}, {}, {"max_insertion": 0.1}, {})
    assert seen.stop == "reached" and seen.metrics["tip_error_m"] < 1e-3


def test_a_filter_started_away_from_the_tip_reacquires_and_confirms_before_acting() -> None:
    # A respawned EKF starts at the entry pose while the tip is 60 mm in: it must not track on
    # inputs alone (every measurement gated out), but re-initialise on the measurements.
    rng = np.random.default_rng(8)
    cfg = EkfConfig(kappa=10.0, sigma=0.5e-3, reacquire_after=10, confirm_after=5)
    ekf = NeedleEKF(np.zeros(6), np.diag([0.5e-3**2] * 3 + [0.02**2] * 3), cfg)
    q_true = np.array([0.005, -0.007, 0.06, 0.12, 0.08, 1.3])
    g_true = pose_from_q(q_true)
    rotation = 1.3  # the stage has turned the bevel this far since the entry
    for k in range(9):
        z = g_true[:3, 3] + rng.normal(scale=0.5e-3, size=3)
        upd = ekf.update(z, None)
        assert not upd.accepted and not upd.reinitialized and not ekf.confirmed, f"measurement {k}: gated, waiting"
    from pliant_core.needle.ekf import reacquire_hint

    z = g_true[:3, 3] + rng.normal(scale=0.5e-3, size=3)
    hint = reacquire_hint(np.eye(4), z, rotation)
    upd = ekf.update(z, hint)
    assert upd.reinitialized and ekf.reinitialized == 1 and not ekf.confirmed
    assert np.linalg.norm(ekf.q[:3] - z) < 1e-12 and abs(ekf.q[5] - 1.3) < 1e-12, "on the measurement, γ from the stage"
    # The heading of the chord from the entry is close to the true heading of a needle that keeps to its line of sight.
    assert abs(hint[0] - math.atan2(0.007, 0.06)) < 0.02 and abs(hint[1] - math.asin(0.005 / np.linalg.norm(z))) < 0.02
    for k in range(5):
        assert not ekf.confirmed, f"not confirmed after {k} acceptances"
        assert ekf.update(g_true[:3, 3] + rng.normal(scale=0.5e-3, size=3)).accepted
    assert ekf.confirmed and np.linalg.norm(ekf.q[:3] - q_true[:3]) < 1e-3
    assert not ekf.update(g_true[:3, 3] + 0.05).accepted and ekf.confirmed, "one outlier does not undo it"
    for _ in range(9):
        ekf.update(g_true[:3, 3] + 0.05)
    assert ekf.reinitialized == 2 and not ekf.confirmed, "ten in a row: re-initialised, unconfirmed"
    with pytest.raises(ConfigError, match="reacquire_after"):
        EkfConfig(reacquire_after=0)
    with pytest.raises(ConfigError, match="reacquire_angle_std"):
        EkfConfig(reacquire_angle_std=math.nan)


def test_targets_that_are_no_points_or_absurdly_far_are_refused() -> None:
    from pliant_core.needle.control import target_problem

    assert target_problem(np.array([0.0, 0.01, 0.08])) is None
    assert "not a finite point" in (target_problem(np.array([np.nan, 0.0, 0.08])) or "")
    assert "farther than 1 m" in (target_problem(np.array([0.0, 0.0, 1e300])) or "")
    assert "farther than 1 m" in (target_problem(np.array([0.8, 0.0, 0.8])) or "")
    assert "not a finite point" in (target_problem(np.array([0.0, 0.08])) or "")


@pytest.mark.parametrize("fraction", [0.05, 0.31, 0.6])
def test_the_dropout_fraction_is_the_long_run_fraction_of_samples_lost(fraction: float) -> None:
    """dropout_probability is the chance a burst starts (p = 0.10 loses 31 %); dropout_fraction
    names the lost fraction itself. 30,000 seeded samples lose it within 0.02 (0 loses none)."""
    from pliant_core.needle.devices import dropout_lost_fraction, dropout_start_probability
    from pliant_core.needle.task import TRACKER_PARAMS, make_tracker
    from pliant_core.params import resolve_table

    p = dropout_start_probability(fraction, 4.0)
    assert dropout_lost_fraction(p, 4.0) == pytest.approx(fraction, abs=1e-12)
    trk = make_tracker(resolve_table(TRACKER_PARAMS, {"dropout_fraction": fraction, "seed": 5}, "tracker"))
    g = np.eye(4)
    for _ in range(30_000):
        trk.sample(g)
    assert trk.dropped / trk.frame == pytest.approx(fraction, abs=0.02), trk.dropped / trk.frame
    assert dropout_start_probability(0.0, 4.0) == 0.0
    assert dropout_lost_fraction(0.10, 4.0) == pytest.approx(0.313, abs=0.001), "the issue's 31 %"


def test_a_dropout_fraction_between_the_sentinel_and_zero_is_refused() -> None:
    from pliant_core.needle.task import TRACKER_PARAMS, make_tracker
    from pliant_core.params import resolve_table

    with pytest.raises(ConfigError, match="dropout_fraction must be -1"):
        make_tracker(resolve_table(TRACKER_PARAMS, {"dropout_fraction": -0.5}, "tracker"))


def test_truth_history_judges_only_where_the_truth_is_known() -> None:
    def pose(x: float, yaw: float = 0.0) -> np.ndarray:
        g = np.eye(4)
        g[:3, :3] = [[math.cos(yaw), -math.sin(yaw), 0], [math.sin(yaw), math.cos(yaw), 0], [0, 0, 1]]
        g[0, 3] = x
        return g

    h = TruthHistory(max_gap_s=0.05)
    assert not h and h.newest == -math.inf and h.at(0.0) is None and h.at(0.0, final=True) is None
    for k in range(11):  # 100 Hz, x = 5 mm/s × t
        h.append(k * 0.01, pose(0.005 * k * 0.01, yaw=0.1 * k))
    h.append(0.40, pose(0.002, yaw=4.0))  # then a 0.3 s gap, as when truth samples are lost
    h.append(0.41, pose(0.00205, yaw=4.1))
    g = h.at(0.05)
    assert g is not None and g[0, 3] == pytest.approx(2.5e-4, abs=1e-15)  # a sample at the stamp
    g = h.at(0.053)
    assert g is not None and g[0, 3] == pytest.approx(2.65e-4, abs=1e-12)  # interpolated
    assert np.allclose(g[:3, :3], pose(0, yaw=0.5)[:3, :3])  # orientation of the nearer sample
    g = h.at(0.058)
    assert g is not None and np.allclose(g[:3, :3], pose(0, yaw=0.6)[:3, :3])
    # Inside the gap the old code used the sample before it (0.75 mm away at 5 mm/s): now no truth.
    assert h.at(0.20) is None and h.at(0.39) is None
    assert h.at(-0.01) is None  # older than every sample
    assert h.at(0.405) is not None
    # Past the newest: wait, unless this is the final judgement and the newest is close enough.
    assert h.at(0.42) is None and h.at(0.42, final=True) is not None and h.at(0.5, final=True) is None
    with pytest.raises(InputError, match="older than the newest"):
        h.append(0.3, pose(0.0))
    with pytest.raises(ConfigError, match="max_gap_s"):
        TruthHistory(max_gap_s=0.0)


def test_truth_history_keeps_a_bounded_window() -> None:
    h = TruthHistory(max_gap_s=0.05, keep=100)
    for k in range(1000):
        h.append(k * 0.01, np.eye(4))
    assert 100 <= len(h.t) <= 200 and h.newest == pytest.approx(9.99)
    assert h.at(9.985) is not None and h.at(0.5) is None


@pytest.mark.parametrize("rate_hz", [40.0, 50.0, 30.0])
def test_a_sim_time_tracker_timer_samples_at_its_rate_on_the_truths_10_ms_grid(rate_hz: float) -> None:
    """A timer due every 1/rate of sim time fires on the clock steps (10 ms) that pass its due
    time, sometimes twice on one step; it must take rate samples a second, each a new instant
    (the rule before, one sample per whole period, took 20 a second at 40 Hz)."""
    taken: list[float] = []
    last: float | None = None
    due = 1.0 / rate_hz
    for step in range(1, 1001):  # 10 s of 10 ms clock steps
        t = round(step * 0.01, 9)
        fires = 0
        while t >= due - 1e-12:
            fires += 1
            due += 1.0 / rate_hz
        for _ in range(fires + (1 if fires and step % 7 == 0 else 0)):  # now and then twice on one step
            if new_sample_instant(last, t, rate_hz):
                taken.append(t)
                last = t
    assert len(taken) == pytest.approx(10 * rate_hz, abs=1)
    assert len(set(taken)) == len(taken), "one instant sampled twice"
    assert max(np.diff(taken)) <= 1.0 / rate_hz + 0.01 + 1e-9
