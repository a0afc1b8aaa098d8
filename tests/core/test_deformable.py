"""Property tests of the deformable-object core (SPEC §1): physics that could fail."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from pliant_core.deformable import FingerConfig, ModelConfig, Region, Simulator, disc_mesh, polygon_mesh
from pliant_core.errors import ConfigError, InputError, StabilityError

R = 0.05


def undamped(**kw: float) -> ModelConfig:
    return ModelConfig(damping=0.0, ground_damping=0.0, **kw)  # type: ignore[arg-type]


def energy_trace(sim: Simulator, samples: int, every: int) -> np.ndarray:
    """Total energy sampled every ``every`` steps, ``samples`` times (J)."""
    out = []
    for _ in range(samples):
        sim.step(every)
        out.append(sim.energies()["total_j"])
    return np.asarray(out)


def cross2(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def perturbed(sim: Simulator, seed: int = 1, scale: float = 1e-3) -> None:
    rng = np.random.default_rng(seed)
    sim.state.xv[:2, : sim.n] += rng.normal(scale=scale, size=(2, sim.n))


# ------------------------------------------------------------------ meshes
def test_disc_mesh_is_a_consistent_triangulation() -> None:
    m = disc_mesh(R, 36)
    assert m.n_boundary == 36 and m.n_points == 127
    assert abs(m.area() - np.pi * R**2) / (np.pi * R**2) < 0.01  # inscribed 36-gon
    tri = m.points[m.triangles]
    area2 = cross2(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    assert np.all(area2 > 0), "every triangle counter-clockwise"
    assert abs(area2.sum() / 2 - m.area()) < 1e-12, "triangles tile the disc exactly"
    assert len(np.unique(m.springs, axis=0)) == m.n_springs
    assert np.all(m.rest_lengths() > 0)
    n = m.inward_normals()
    assert np.allclose(n, -m.boundary / R, atol=1e-12)


def test_polygon_mesh_of_a_square_and_bad_outlines() -> None:
    m = polygon_mesh([[0, 0], [0.1, 0], [0.1, 0.1], [0, 0.1]], 40)
    assert abs(m.area() - 0.01) < 1e-12
    tri = m.points[m.triangles]
    assert abs(cross2(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]).sum() / 2 - 0.01) < 1e-9
    assert m.n_points > 40, "interior points were added"
    with pytest.raises(ConfigError, match="intersects itself"):
        polygon_mesh([[0, 0], [1, 1], [1, 0], [0, 1]])
    with pytest.raises(ConfigError, match="zero area"):
        polygon_mesh([[0, 0], [1, 0], [2, 0]])
    with pytest.raises(ConfigError, match="at least 3 points"):
        polygon_mesh([[0, 0], [1, 0]])


def test_regions_scale_the_springs_they_contain() -> None:
    m = disc_mesh(R, 36, regions=(Region("half_plane", stiffness_scale=2.0, normal=(1.0, 0.0), offset=0.0),))
    mid = m.points[m.springs].mean(axis=1)
    assert np.all(m.spring_k_scale[mid[:, 0] >= 0] == 2.0)
    assert np.all(m.spring_k_scale[mid[:, 0] < 0] == 1.0)
    with pytest.raises(ConfigError, match="stiffness_scale must be a finite number > 0"):
        Region("circle", radius=0.01, stiffness_scale=-1.0)


# ------------------------------------------------------------------ dynamics
def test_rest_shape_is_an_equilibrium() -> None:
    sim = Simulator(disc_mesh(R, 36), ModelConfig(), [FingerConfig(node=i) for i in range(0, 36, 3)])
    assert np.abs(sim.forces(sim.state.xv, sim.state.q)).max() < 1e-12
    sim.step(500)
    assert np.abs(sim.positions() - sim.mesh.points).max() < 1e-12


def test_energy_drift_is_bounded_without_damping() -> None:
    probe = Simulator(disc_mesh(R, 36), undamped(dt=1e-3))
    sim = Simulator(disc_mesh(R, 36), undamped(dt=0.25 * probe.dt_limit))
    perturbed(sim)
    e0 = sim.energies()["total_j"]
    e = energy_trace(sim, 400, 25)
    assert np.max(np.abs(e - e0)) / e0 < 0.05, "symplectic Euler: bounded oscillation"
    assert abs(e[-40:].mean() - e[:40].mean()) / e0 < 0.01, "no secular drift"


def test_energy_decays_with_damping() -> None:
    sim = Simulator(disc_mesh(R, 36), ModelConfig())
    perturbed(sim)
    e0 = sim.energies()["total_j"]
    trace = energy_trace(sim, 200, 2).tolist()
    assert max(trace) <= e0 * (1 + 1e-9)
    assert trace[-1] < 1e-6 * e0
    # The numerical energy of symplectic Euler oscillates within a period; sampled every
    # 40 ms it must fall monotonically.
    coarse = trace[4::5]
    assert all(b < a for a, b in itertools.pairwise(coarse)), "monotone decay"


def test_momentum_is_conserved_without_ground_damping_or_external_force() -> None:
    sim = Simulator(disc_mesh(R, 36), ModelConfig(ground_damping=0.0, maxwell_stiffness=20.0, dt=2e-3))
    perturbed(sim)
    rng = np.random.default_rng(3)
    sim.state.xv[2:] = rng.normal(scale=0.01, size=(2, sim.n))
    p0 = sim.momentum()
    sim.step(2000)
    assert np.abs(sim.momentum() - p0).max() < 1e-14
    assert np.abs(p0).max() > 1e-6


def test_convergence_as_dt_shrinks() -> None:
    mesh = disc_mesh(R, 36)
    limit = Simulator(mesh, ModelConfig(dt=1e-4)).dt_limit
    T = 0.1

    def run(dt: float) -> np.ndarray:
        sim = Simulator(mesh, ModelConfig(dt=dt))
        perturbed(sim, scale=2e-3)
        sim.step(round(T / dt))
        return sim.positions()

    dts = [limit / 2, limit / 4, limit / 8]
    dts = [T / round(T / dt) for dt in dts]
    ref = run(T / round(T / (limit / 64)))
    errs = [np.abs(run(dt) - ref).max() for dt in dts]
    assert errs[0] > errs[1] > errs[2]
    assert errs[0] / errs[1] > 1.6 and errs[1] / errs[2] > 1.6, f"first order expected, errors {errs}"


def test_symmetric_object_loaded_symmetrically_stays_symmetric() -> None:
    mesh = disc_mesh(R, 36)
    sim = Simulator(mesh, ModelConfig(), [FingerConfig(node=0), FingerConfig(node=18)])
    sim.set_forces([0, 1], [[-0.8, 0.3], [0.8, -0.3]])  # a half-turn maps one load onto the other
    sim.step(1500)
    p = sim.positions()
    rest = mesh.points
    mirror = np.array([np.argmin(np.linalg.norm(rest + q, axis=1)) for q in rest])
    assert np.abs(rest[mirror] + rest).max() < 1e-12
    assert np.abs(p[mirror] + p).max() < 1e-9
    assert np.abs(p - rest).max() > 1e-3, "the load did deform the object"


def test_pushing_contact_never_pulls() -> None:
    sim = Simulator(disc_mesh(R, 36), ModelConfig(dt=2e-3), [FingerConfig(node=0, mode="pushing", gap=0.001)])
    n = sim.normals[0]
    rest = sim.mesh.points[0]
    forces = []
    for target in (rest + 0.01 * n, rest - 0.02 * n, rest + 0.015 * n, rest - 0.03 * n):
        sim.set_position_targets([0], [target])
        for _ in range(300):
            sim.step()
            fc = sim.contact_forces()[0]
            forces.append(fc)
            assert fc @ n >= 0.0
            assert abs(fc[0] * n[1] - fc[1] * n[0]) < 1e-12, "force only along the inward normal"
    f = np.asarray(forces) @ n
    assert f.max() > 0.1, "the finger did push"
    assert np.sum(f == 0.0) > 100, "and separated when retracted, with exactly zero force"


def test_unstable_dt_is_refused_and_a_stable_one_runs() -> None:
    mesh = disc_mesh(R, 36)
    limit = Simulator(mesh, ModelConfig(dt=1e-4)).dt_limit
    with pytest.raises(StabilityError, match=r"must be < .* s"):
        Simulator(mesh, ModelConfig(dt=1.5 * limit))
    sim = Simulator(mesh, ModelConfig(dt=0.95 * limit))
    perturbed(sim)
    e0 = sim.energies()["total_j"]
    sim.step(5000)
    assert sim.energies()["total_j"] < e0


def test_implicit_integrator_is_stable_beyond_the_explicit_limit_and_agrees() -> None:
    mesh = disc_mesh(R, 36)
    stiff = ModelConfig(stiffness=500.0, dt=1e-4)
    limit = Simulator(mesh, stiff).dt_limit
    fingers = [FingerConfig(node=0), FingerConfig(node=18)]
    targets = [[R + 0.005, 0.0], [-R - 0.005, 0.0]]
    imp = Simulator(mesh, ModelConfig(stiffness=500.0, dt=5 * limit, integrator="implicit"), fingers)
    imp.set_position_targets([0, 1], targets)
    imp.step(round(3.0 / imp.cfg.dt))
    exp = Simulator(mesh, ModelConfig(stiffness=500.0, dt=0.5 * limit), fingers)
    exp.set_position_targets([0, 1], targets)
    exp.step(round(3.0 / exp.cfg.dt))
    assert np.abs(imp.positions() - exp.positions()).max() < 1e-5
    assert np.abs(imp.positions() - mesh.points).max() > 1e-3


def test_bad_commands_are_rejected_and_change_nothing() -> None:
    sim = Simulator(disc_mesh(R, 36), ModelConfig(), [FingerConfig(node=0, force_limit=2.0, reach=0.02)])
    before = sim.state.inputs.copy()
    with pytest.raises(InputError, match="NaN"):
        sim.set_forces([0], [[np.nan, 0.0]])
    with pytest.raises(InputError, match=r"expected shape \(1, 2\)"):
        sim.set_forces([0], [[1.0, 0.0, 0.0]])
    with pytest.raises(InputError, match=r"is 3 N; limit 2 N"):
        sim.set_forces([0], [[3.0, 0.0]])
    with pytest.raises(InputError, match=r"reach is 0\.02 m"):
        sim.set_position_targets([0], [[R + 0.05, 0.0]])
    with pytest.raises(InputError, match="out of range"):
        sim.set_forces([4], [[0.0, 0.0]])
    assert np.array_equal(sim.state.inputs, before) and not sim.state.force_mode.any()


def test_fingers_hold_position_when_commands_time_out() -> None:
    sim = Simulator(disc_mesh(R, 36), ModelConfig(), [FingerConfig(node=0)], command_timeout_s=0.1)
    sim.set_forces([0], [[1.0, 0.0]])
    sim.step(round(0.08 / sim.cfg.dt))
    assert sim.state.force_mode[0] and not sim.state.held[0]
    sim.step(round(0.05 / sim.cfg.dt))
    assert sim.state.held[0] and not sim.state.force_mode[0]
    held_at = sim.state.inputs[0].copy()
    sim.step(round(3.0 / sim.cfg.dt))
    assert np.linalg.norm(sim.finger_positions()[0] - held_at) < 5e-4
    assert np.linalg.norm(sim.finger_velocities()[0]) < 1e-3


def test_finger_speed_limit() -> None:
    sim = Simulator(disc_mesh(R, 36), ModelConfig(), [FingerConfig(node=0, speed_limit=0.05, force_limit=10.0)])
    sim.set_forces([0], [[10.0, 0.0]])
    top = 0.0
    for _ in range(200):
        sim.step()
        top = max(top, float(np.linalg.norm(sim.finger_velocities()[0])))
    assert 0.049 < top <= 0.05 + 1e-12


def test_maxwell_branch_relaxes_a_held_stretch() -> None:
    mesh = disc_mesh(R, 36)
    fingers = [FingerConfig(node=0, servo_kp=400.0), FingerConfig(node=18, servo_kp=400.0)]
    targets = [[R + 0.004, 0.0], [-R - 0.004, 0.0]]

    def force_trace(cfg: ModelConfig) -> tuple[float, float]:
        sim = Simulator(mesh, cfg, fingers)
        sim.set_position_targets([0, 1], targets)
        sim.step(round(1.0 / cfg.dt))
        early = float(np.linalg.norm(sim.contact_forces()[0]))
        sim.step(round(6.0 / cfg.dt))
        return early, float(np.linalg.norm(sim.contact_forces()[0]))

    early, late = force_trace(ModelConfig(maxwell_stiffness=100.0, maxwell_damping=200.0, dt=1.5e-3))
    assert late < 0.6 * early, f"stress relaxation expected: {early:.4f} N → {late:.4f} N"
    early, late = force_trace(ModelConfig(dt=3e-3))
    assert abs(late - early) / early < 0.02, "a pure Kelvin–Voigt object does not relax"


def test_heterogeneous_object_stiff_half_deforms_less() -> None:
    region = Region("half_plane", stiffness_scale=3.0, normal=(1.0, 0.0), offset=0.0)
    mesh = disc_mesh(R, 36, regions=(region,))
    sim = Simulator(mesh, ModelConfig(dt=2e-3), [FingerConfig(node=0), FingerConfig(node=18)])
    sim.set_forces([0, 1], [[0.5, 0.0], [-0.5, 0.0]])
    sim.step(round(4.0 / sim.cfg.dt))
    stiff_side, soft_side = (sim.positions() - mesh.points)[[0, 18], 0]
    assert stiff_side > 1e-3 and soft_side < -1e-3
    assert stiff_side < 0.7 * -soft_side, f"stiff half moved {stiff_side:.4f} m, soft half {soft_side:.4f} m"


def test_target_point_follows_the_mesh_barycentrically() -> None:
    sim = Simulator(disc_mesh(R, 36), ModelConfig(), target_point=(0.012, -0.007))
    assert np.allclose(sim.target_position(), [0.012, -0.007], atol=1e-15)
    sim.state.xv[0] += 0.01
    assert np.allclose(sim.target_position(), [0.022, -0.007], atol=1e-15)
    with pytest.raises(ConfigError, match="outside the object"):
        Simulator(disc_mesh(R, 36), ModelConfig(), target_point=(0.2, 0.0))


@pytest.mark.parametrize("mode", ["attached", "pushing"])
def test_implicit_step_reusing_its_jacobian_is_as_close_to_the_physics(mode: str,
                                                                      monkeypatch: pytest.MonkeyPatch) -> None:
    """The implicit step reuses its Jacobian and factorization for a few steps (5-9× faster at
    n_boundary 36-144). Measured against the semi-implicit integrator at a small step, it
    is as close as a fresh Jacobian every step, with fingers servoing or pushing (contacts
    opening and closing)."""
    import pliant_core.deformable.model as model

    mesh = disc_mesh(R, 36)

    def run(dt: float, integrator: str, every: int, refresh: int) -> np.ndarray:
        monkeypatch.setattr(model, "IMPLICIT_REFRESH_STEPS", refresh)
        if mode == "attached":
            fingers = [FingerConfig(node=k) for k in range(0, 36, 3)]
        else:
            fingers = [FingerConfig(node=k, mode="pushing", gap=0.001) for k in (0, 12, 24)]
        sim = Simulator(mesh, ModelConfig(stiffness=50.0, dt=dt, integrator=integrator), fingers)
        if mode == "attached":
            rng = np.random.default_rng(1)
            sim.set_position_targets(range(12), sim.finger_positions() + rng.normal(scale=0.004, size=(12, 2)))
        else:
            sim.set_forces([0, 1, 2], np.array([[-0.8, 0.0], [0.4, -0.64], [0.4, 0.64]]))
        out = []
        for _ in range(250):
            sim.step(every)
            out.append(sim.positions().copy())
        return np.array(out)

    physics = run(0.0005, "semi_implicit", 8, 1)
    fresh = np.abs(run(0.004, "implicit", 1, 1) - physics).max()
    reused = np.abs(run(0.004, "implicit", 1, model.IMPLICIT_REFRESH_STEPS) - physics).max()
    assert np.abs(physics - physics[0]).max() > 3e-3, "the object moved"
    assert reused <= 1.1 * fresh, (reused, fresh)
