"""Shape-control core (SPEC §2): curves, correspondence, planners, finger control, metrics
and the closed loop in experiment mode."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from pliant_core.deformable import disc_mesh
from pliant_core.deformable.statics import StaticModel
from pliant_core.errors import ConfigError, InputError, PlanningError
from pliant_core.shape.control import FingerController, FingerGains
from pliant_core.shape.correspondence import isotonic, ordered_params, shortest_distance_targets
from pliant_core.shape.curves import curve_from_config
from pliant_core.shape.experiment import run_shape_experiment
from pliant_core.shape.metrics import ShapeMetrics, settle_time
from pliant_core.shape.planners import EstimationPlanner, OptimizationPlanner, ShortestDistancePlanner

R = 0.05
ELLIPSE = {"kind": "ellipse", "a": 0.06, "b": 0.04}
SQUARE = {"kind": "square", "side": 0.0886}
CIRCLE = disc_mesh(R, 36).boundary
SIM = {"finger_mass": 0.2}


# ------------------------------------------------------------------ curves
def test_curves_have_the_right_size_and_orientation() -> None:
    e = curve_from_config(ELLIPSE)
    assert abs(e.area - math.pi * 0.06 * 0.04) / (math.pi * 0.06 * 0.04) < 1e-4
    sq = curve_from_config({**SQUARE, "rotation": 0.3, "centre": [0.01, -0.02]})
    assert abs(sq.area - 0.0886**2) < 1e-9 and abs(sq.length - 4 * 0.0886) < 1e-9
    assert np.allclose(sq.centroid, [0.01, -0.02], atol=1e-12)
    cw = curve_from_config({"kind": "polygon", "vertices": [[0, 0], [0, 1], [1, 1], [1, 0]]})
    assert cw.area > 0, "a clockwise polygon is reoriented"
    p = curve_from_config({"kind": "parametric", "x": "0.05*cos(t)", "y": "0.03*sin(t) + 0.005*sin(3*t)"})
    assert abs(p.area - math.pi * 0.05 * 0.03) / p.area < 1e-3
    s = np.array([0.0, 0.01, 0.1, e.length - 1e-3, e.length + 0.02])
    pts = e.point_at(s)
    assert np.allclose(pts[0], [0.06, 0.0]) and np.allclose(pts[-1], e.point_at(0.02)[0])
    _, d = e.closest(pts)
    assert d.max() < 1e-12


@pytest.mark.parametrize("spec", [
    {"kind": "ellipse", "a": 0.06, "b": 0.04}, {"kind": "circle", "radius": 0.05},
    {"kind": "rectangle", "width": 0.08, "height": 0.05}, {"kind": "square", "side": 0.08},
    {"kind": "polygon", "vertices": [[0.04, 0.0], [0.0, 0.03], [-0.04, 0.0], [0.0, -0.05]]},
    {"kind": "parametric", "x": "0.05*cos(t)", "y": "0.03*sin(t) + 0.005*sin(3*t)"},
])
def test_every_kind_takes_centre_and_rotation(spec: dict) -> None:
    """A polygon refused them ("unknown key(s)"), though every other kind took them."""
    base = curve_from_config(spec)
    moved = curve_from_config({**spec, "centre": [0.01, -0.02], "rotation": 0.7})
    c, s_ = math.cos(0.7), math.sin(0.7)
    want = base.centroid @ np.array([[c, s_], [-s_, c]]) + [0.01, -0.02]
    assert np.allclose(moved.centroid, want, atol=1e-9) and abs(moved.area - base.area) < 1e-9 * max(base.area, 1)


@pytest.mark.parametrize(
    ("spec", "message"),
    [
        ({"kind": "polygon", "vertices": [[0, 0], [1, 1], [1, 0], [0, 1]]}, "intersects itself"),
        ({"kind": "parametric", "x": "0.05*cos(t + 0.013)", "y": "0.05*sin(2*t)"}, "intersects itself"),
        ({"kind": "ellipse", "a": 0.06, "b": 1e-9}, "degenerate"),
        ({"kind": "ellipse", "a": 0.06}, "missing 'b'"),
        ({"kind": "ellipse", "a": 0.06, "b": 0.04, "colour": 1}, r"unknown key\(s\) \['colour'\]"),
        ({"kind": "blob"}, "kind 'blob' not in"),
        ({"kind": "square", "side": -1}, "side must be a finite number > 0"),
        ({"kind": "parametric", "x": "__import__('os')", "y": "t"}, "only the functions"),
        ({"kind": "parametric", "x": "cos(t) + q", "y": "t"}, "unknown name 'q'"),
    ],
)
def test_bad_desired_shapes_get_clear_errors(spec: dict[str, object], message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        curve_from_config(spec)


# ------------------------------------------------------------------ correspondence
def test_isotonic_regression() -> None:
    assert np.allclose(isotonic(np.array([1.0, 3.0, 2.0, 4.0])), [1.0, 2.5, 2.5, 4.0])
    y = np.random.default_rng(0).normal(size=50)
    fit = isotonic(y)
    assert np.all(np.diff(fit) >= -1e-15) and abs(fit.sum() - y.sum()) < 1e-9


def test_shortest_distance_keeps_the_contacts_in_order_on_the_curve() -> None:
    for spec in (ELLIPSE, SQUARE, {**ELLIPSE, "rotation": 2.0}):
        c = curve_from_config(spec)
        s = ordered_params(c, CIRCLE, 1e-3)
        assert np.all(np.diff(s) >= 1e-3 - 1e-12) and s[-1] - s[0] < c.length
        targets = shortest_distance_targets(c, CIRCLE)
        assert c.closest(targets)[1].max() < 1e-12


# ------------------------------------------------------------------ planners
def _criterion(planner: OptimizationPlanner, targets: np.ndarray) -> float:
    c = planner.curve
    s, _ = c.closest(targets)
    s = np.unwrap(s / c.length * 2 * np.pi) * c.length / (2 * np.pi)
    rest = np.linalg.norm(np.roll(CIRCLE, -1, axis=0) - CIRCLE, axis=1)
    return planner.objective(s, CIRCLE, rest * c.length / rest.sum())


@pytest.mark.parametrize("spec", [ELLIPSE, SQUARE])
def test_optimization_planner_beats_shortest_distance_on_its_criterion(spec: dict[str, object]) -> None:
    c = curve_from_config(spec)
    opt = OptimizationPlanner(c, stiffness=50.0)
    t_opt = opt.plan(CIRCLE)
    t_sd = ShortestDistancePlanner(c).plan(CIRCLE)
    assert c.closest(t_opt)[1].max() < 1e-12, "targets lie on the desired curve"
    s = ordered_params(c, t_opt, 0.0)
    assert np.all(np.diff(s) > 0), "contact order preserved"
    assert _criterion(opt, t_opt) < _criterion(opt, t_sd)
    spacing = np.linalg.norm(np.roll(t_opt, -1, axis=0) - t_opt, axis=1)
    spacing_sd = np.linalg.norm(np.roll(t_sd, -1, axis=0) - t_sd, axis=1)
    assert spacing.std() < spacing_sd.std(), "more even spacing than the nearest points"
    # Set up once, then re-solved warm with the same workspace.
    solver = opt._solver
    again = opt.replan(CIRCLE)
    assert opt._solver is solver and np.abs(again - t_opt).max() < 1e-9


def test_planner_failures_are_clear_errors() -> None:
    c = curve_from_config(ELLIPSE)
    with pytest.raises(PlanningError, match=r"unreachable: contact \d+ would move"):
        OptimizationPlanner(c, max_displacement=0.005).plan(CIRCLE)
    with pytest.raises(PlanningError, match="OSQP maximum iterations reached"):
        OptimizationPlanner(c, osqp_max_iter=1).plan(CIRCLE)
    with pytest.raises(PlanningError, match="unreachable"):
        big = curve_from_config({"kind": "circle", "radius": 0.2})
        ShortestDistancePlanner(big, max_displacement=0.03).plan(CIRCLE)


def test_estimation_planner_jacobian_matches_the_model() -> None:
    mesh = disc_mesh(R, 36)
    model = StaticModel(mesh, 50.0, list(range(36)))
    est = EstimationPlanner(curve_from_config(ELLIPSE), model, broyden=False)
    rng = np.random.default_rng(2)
    d = rng.normal(scale=5e-5, size=(36, 2))
    p1 = CIRCLE + d
    f0 = est.features(model.points(CIRCLE)[:36], CIRCLE)
    f1 = est.features(model.points(p1)[:36], p1)
    pred = f0 + est.J @ d.reshape(-1)
    # Radial features are piecewise linear (a ray may change edge), hence the tolerance.
    assert np.abs(f1 - pred).max() < 0.15 * np.abs(f1 - f0).max(), "first-order model of the features"
    step = est.plan(CIRCLE, CIRCLE) - CIRCLE
    assert np.linalg.norm(step, axis=1).max() <= 0.002 + 1e-12, "step limited"


# ------------------------------------------------------------------ finger control
def test_controller_laws_and_independence() -> None:
    g = FingerGains(kp=100.0, ki=0.0, kd=0.0, rho=0.5, epsilon=0.002)
    p = np.array([[0.01, 0.0], [0.0, 0.0]])
    pd = FingerController(2, g, "pd").update(p, np.zeros((2, 2)), np.zeros((2, 2)), 0.01)
    assert np.allclose(pd[0], [-1.0, 0.0]) and np.allclose(pd[1], 0.0)
    rob = FingerController(2, g, "robust").update(p, np.zeros((2, 2)), np.zeros((2, 2)), 0.01)
    assert np.allclose(rob[0], [-1.5, 0.0]), "full robust term outside the boundary layer"
    inside = FingerController(1, g, "robust").update(np.array([[0.001, 0.0]]), np.zeros((1, 2)),
                                                     np.zeros((1, 2)), 0.01)
    assert np.allclose(inside[0], [-0.1 - 0.25, 0.0]), "scaled inside the boundary layer (no chattering)"
    a = FingerController(2, FingerGains(), "robust")
    b = FingerController(2, FingerGains(), "robust")
    pa = np.array([[0.01, 0.0], [0.0, 0.02]])
    pb = np.array([[0.01, 0.0], [0.05, -0.03]])
    ua = a.update(pa, np.zeros((2, 2)), np.zeros((2, 2)), 0.01)
    ub = b.update(pb, np.zeros((2, 2)), np.zeros((2, 2)), 0.01)
    assert np.array_equal(ua[0], ub[0]), "finger 0 ignores finger 1's data"
    with pytest.raises(InputError, match="desired must be finite"):
        a.update(pa, np.zeros((2, 2)), np.full((2, 2), np.nan), 0.01)


def test_anti_windup_stops_the_integrator_while_saturated() -> None:
    g = FingerGains(kp=10.0, ki=10.0, kd=0.0, rho=0.0, force_limit=1.0, integral_limit=50.0)
    c = FingerController(1, g, "pi")
    far = np.array([[1.0, 0.0]])  # 1 m of error: saturated at once
    for _ in range(100):
        u = c.update(far, np.zeros((1, 2)), np.zeros((1, 2)), 0.01)
        assert np.linalg.norm(u) <= 1.0 + 1e-12
    assert np.linalg.norm(c.integral) <= 0.011, "integrated only until saturation"
    # Back near the target the output leaves saturation at once (no wound-up integral).
    u = c.update(np.array([[0.001, 0.0]]), np.zeros((1, 2)), np.zeros((1, 2)), 0.01)
    assert np.linalg.norm(u) < 1.0


@pytest.mark.parametrize("mode", ["pi", "pd", "robust", "position"])
def test_scalar_and_vectorised_laws_agree(mode: str) -> None:
    """The per-finger plain-Python law (few fingers) and the numpy one are the same law: the
    same commands and integrator state over a run that saturates, clamps the integral and
    crosses the robust term's boundary layer."""
    rng = np.random.default_rng(7)
    g = FingerGains(kp=150.0, ki=300.0, kd=6.0, rho=0.2, epsilon=0.001, force_limit=2.0, integral_limit=0.5)
    a = FingerController(3, g, mode, vectorised=False)
    b = FingerController(3, g, mode, vectorised=True)
    saturated = clamped = inside = 0
    for k in range(400):
        scale = 0.03 if k % 50 < 25 else 0.0005  # far (saturated) and near (boundary layer)
        p, pd = rng.normal(scale=scale, size=(3, 2)), rng.normal(scale=scale, size=(3, 2))
        v, ff = rng.normal(scale=0.05, size=(3, 2)), rng.normal(scale=0.5, size=(3, 2))
        ua = a.update(p, v, pd, 0.01, ff if k % 3 else None)
        ub = b.update(p, v, pd, 0.01, ff if k % 3 else None)
        assert np.allclose(ua, ub, rtol=1e-12, atol=1e-14), k
        assert np.allclose(a.integral, b.integral, rtol=1e-12, atol=1e-15) and np.array_equal(a.saturated, b.saturated)
        saturated += int(b.saturated.sum())
        clamped += int((np.linalg.norm(b.integral, axis=1) >= 0.5 / 300.0 * (1 - 1e-9)).sum())
        inside += int((np.linalg.norm(p - pd, axis=1) < 0.001).sum())
    if mode != "position":
        assert saturated > 50 and inside > 50
    if mode in ("pi", "robust"):
        assert clamped > 50
    with pytest.raises(InputError, match="velocity must be finite"):
        a.update(p, np.full((3, 2), np.inf), pd, 0.01)


def test_settle_time_and_metrics() -> None:
    t = np.arange(6.0)
    assert settle_time(t, np.array([5, 1, 0.1, 2, 0.05, 0.01]), 0.5) == 4.0
    assert math.isnan(settle_time(t, np.ones(6), 0.5))
    m = ShapeMetrics(R)
    m.update(0.0, np.zeros((2, 2)), np.ones((2, 2)) * 0.003, np.array([[1.0, 0.0], [0.0, 2.0]]))
    m.update(1.0, np.ones((2, 2)) * 0.003, np.ones((2, 2)) * 0.003)
    s = m.summary()
    assert abs(s["rms_error_initial_m"] - 0.003 * math.sqrt(2)) < 1e-15 and s["rms_error_final_m"] == 0.0
    assert s["peak_finger_force_n"] == 2.0 and abs(s["finger_travel_m"] - 2 * 0.003 * math.sqrt(2)) < 1e-15
    assert s["time_to_1pct_of_initial_s"] == 1.0


# ------------------------------------------------------------------ closed loop
@pytest.mark.parametrize("spec", [ELLIPSE, SQUARE])
@pytest.mark.parametrize("scale", [0.7, 1.3])
def test_shape_control_converges_with_the_model_stiffness_off_by_30_percent(spec: dict[str, object],
                                                                            scale: float) -> None:
    res = run_shape_experiment(SIM, {"desired_shape": json.dumps(spec), "model_stiffness_scale": scale,
                                     "task_duration_s": 6.0}, {"model_stiffness_scale": scale})
    m = res.metrics
    assert m["rms_error_final_rel"] < 0.01, m
    assert m["rms_error_final_m"] < 0.01 * m["rms_error_initial_m"]
    assert m["peak_finger_force_n"] <= 10.0
    assert m["time_to_1pct_of_initial_s"] < 4.0


def test_the_default_gains_hold_through_24_ms_of_delay_and_the_decentralized_ones_60() -> None:
    """The loop's delay margin, offline: with commands taking effect 24 ms after their state
    (beyond the latency goal of two control periods) the default gains meet the goal, and at
    32 ms they ring; the decentralized scenario's gains (its params file) still meet it at 60 ms,
    and without delay. The gains used before (kp 150, kd 6, ki 300, rho 0.2 N, eps 1 mm) rang
    at 16 ms."""
    from pathlib import Path

    import yaml

    path = Path(__file__).resolve().parents[2] / "config" / "params" / "shape_decentralized.yaml"
    soft = yaml.safe_load(path.read_text())["/**"]["ros__parameters"]
    plan = {"task_duration_s": 6.0}
    held = run_shape_experiment(SIM, plan, {}, command_delay_s=0.024).metrics
    assert held["rms_error_final_rel"] < 0.01, held
    rang = run_shape_experiment(SIM, plan, {}, command_delay_s=0.032).metrics
    assert rang["rms_error_final_rel"] > 0.03, rang
    old = {"kp": 150.0, "kd": 6.0, "ki": 300.0, "rho": 0.2, "epsilon": 0.001}
    assert run_shape_experiment(SIM, plan, old, command_delay_s=0.016).metrics["rms_error_final_rel"] > 0.03
    for delay in (0.0, 0.06):
        soft_run = run_shape_experiment(SIM, plan, soft, command_delay_s=delay).metrics
        assert soft_run["rms_error_final_rel"] < 0.01, (delay, soft_run)
    with pytest.raises(ConfigError, match="command_delay_s must be between 0 and 1 s"):
        run_shape_experiment(SIM, plan, {}, command_delay_s=-0.01)


def test_experiment_is_deterministic_and_estimation_planner_converges() -> None:
    args = (SIM, {"planner": "estimation", "task_duration_s": 5.0}, {})
    a, b = run_shape_experiment(*args), run_shape_experiment(*args)
    timing = ("planner_solve_time_max_s", "planner_solve_time_p99_s")  # wall-clock, not state
    same = [json.dumps({k: v for k, v in r.metrics.items() if k not in timing}, sort_keys=True) for r in (a, b)]
    assert same[0] == same[1]  # NaN-safe comparison
    assert a.trace.rms == b.trace.rms
    assert a.metrics["rms_error_final_rel"] < 0.01
    assert a.metrics["rms_error_final_m"] < 0.05 * a.metrics["rms_error_initial_m"]


@pytest.mark.parametrize("k", [0.7, 1.3])
def test_the_estimation_planner_reaches_the_square_under_a_wrong_model(k: float) -> None:
    """Model stiffness 30 % low / high, square: < 0.1 % of R (0.96-1.25 % with 72 rays spread
    evenly, which measure chords between the fingers that no finger can bring onto a corner)."""
    square = json.dumps({"kind": "square", "side": 0.0886})
    plan = {"planner": "estimation", "desired_shape": square, "model_stiffness_scale": k, "task_duration_s": 6.0}
    ctrl = {"model_stiffness_scale": k}
    through = run_shape_experiment(SIM, plan, ctrl).metrics
    assert through["rms_error_final_rel"] < 1e-3, through
    even = run_shape_experiment(SIM, {**plan, "estimation_rays": 72}, ctrl).metrics
    assert even["rms_error_final_rel"] > 0.005, "the even rays leave the corners off"


def test_position_based_control_leaves_an_error_on_a_heterogeneous_object() -> None:
    sim = {**SIM, "dt": 0.002, "regions": json.dumps([{"kind": "half_plane", "normal": [1, 0], "offset": 0.0,
                                          "stiffness_scale": 4.0}])}
    plan = {"task_duration_s": 6.0}
    pos = run_shape_experiment(sim, plan, {"control_mode": "position"}).metrics
    rob = run_shape_experiment(sim, plan, {"control_mode": "robust"}).metrics
    assert rob["rms_error_final_rel"] < 0.01
    assert pos["rms_error_final_m"] > 5 * rob["rms_error_final_m"], (pos, rob)


def test_contact_guard_refuses_plans_no_finger_can_reach() -> None:
    from pliant_core.deformable.config import SIM_PARAMS
    from pliant_core.shape.task import contact_guard

    sim = {k: p.default for k, p in SIM_PARAMS.items()}
    guard = contact_guard(sim)
    rest = guard.rest
    assert rest.shape == (36, 2) and np.allclose(np.linalg.norm(rest, axis=1), 0.05), "the disc's boundary"
    near = rest * 1.2  # every contact 1 cm out: a plausible plan
    assert np.array_equal(guard.check(near), near)
    far = near.copy()
    far[7] += [1.0, 0.0]  # one contact 1 m away (the hostile test's plan)
    with pytest.raises(InputError, match=r"finger 7 is 1\.\d+ m from its rest point, beyond finger_reach 0\.1 m"):
        guard.check(far)
    with pytest.raises(InputError, match="not all finite"):
        guard.check(np.where(np.arange(36)[:, None] == 3, 1e300 * np.inf, near))
    with pytest.raises(InputError, match="35 points for 36 fingers"):
        guard.check(near[:35])


def test_feature_rays_meet_any_star_shaped_curve_even_through_its_vertices() -> None:
    """Property test over 200 seeded star-shaped polygons (3-60 vertices, radii 0.2-1.8 of
    the mean): every ray from the centre meets the curve at a point on it, rays through the
    vertices included. A ray through a vertex used to miss by rounding (u = -8e-15) and the
    estimation planner refused the object's own rest circle."""
    from pliant_core.shape.curves import radial_distances

    rng = np.random.default_rng(21)
    for _ in range(200):
        n = int(rng.integers(3, 61))
        theta = np.sort(rng.uniform(0, 2 * np.pi, n))
        if np.diff(np.concatenate([theta, theta[:1] + 2 * np.pi])).max() >= np.pi:
            continue  # a gap of π or more: the centre is not inside
        radius = 0.05 * rng.uniform(0.2, 1.8, n)
        centre = rng.normal(scale=0.01, size=2)
        poly = centre + radius[:, None] * np.stack([np.cos(theta), np.sin(theta)], axis=1)
        rays = np.concatenate([theta, rng.uniform(0, 2 * np.pi, 50)])
        r = radial_distances(poly, centre, rays)
        assert np.all(np.isfinite(r)) and np.all(r > 0)
        hits = centre + r[:, None] * np.stack([np.cos(rays), np.sin(rays)], axis=1)
        assert np.allclose(r[:n], radius, rtol=1e-9), "a ray through a vertex ends at that vertex"
        edges = np.roll(poly, -1, axis=0) - poly
        rel = hits[:, None, :] - poly[None, :, :]
        t = np.clip(np.einsum("hkj,kj->hk", rel, edges) / np.einsum("kj,kj->k", edges, edges), 0, 1)
        gap = np.linalg.norm(rel - t[..., None] * edges[None], axis=2).min(axis=1)
        assert gap.max() < 1e-12, "every crossing lies on the curve"
    disc = disc_mesh(R, 36).boundary  # the rest circle, with rays through every vertex
    angles = np.arctan2(disc[:, 1], disc[:, 0])
    assert np.allclose(radial_distances(disc, np.zeros(2), angles), R, rtol=1e-9)


def test_gains_set_while_running_take_effect_and_bad_ones_change_nothing() -> None:
    """What the finger_controller's live parameters call: a new kp scales the next command; a
    gain the controller refuses (ConfigError) leaves the old gains in force."""
    ctrl = FingerController(1, FingerGains(ki=0.0, kd=0.0, rho=0.0), "pi")
    p, v, p_d = np.zeros((1, 2)), np.zeros((1, 2)), np.array([[0.001, 0.0]])
    before = ctrl.update(p, v, p_d, 0.01)
    kp = FingerGains().kp
    ctrl.set_gains(kp=2.0 * kp)
    assert np.allclose(ctrl.update(p, v, p_d, 0.01), 2.0 * before)
    with pytest.raises(ConfigError, match="epsilon"):
        ctrl.set_gains(epsilon=0.0)
    assert ctrl.g.kp == 2.0 * kp and ctrl.g.epsilon == FingerGains().epsilon
