"""The live view's geometry: covariance ellipsoids, trails and each task's glyphs."""

from __future__ import annotations

import numpy as np
import pytest

from pliant_core.errors import InputError
from pliant_core.rotations import matrix_from_quaternion, quaternion_from_matrix
from pliant_core.viz import Trail, covariance_ellipsoid, needle_scene, shape_scene, target_scene


def test_covariance_ellipsoid_recovers_axes_and_orientation_of_random_covariances() -> None:
    rng = np.random.default_rng(7)
    for _ in range(200):
        r, _ = np.linalg.qr(rng.normal(size=(3, 3)))
        sd = rng.uniform(1e-5, 1e-2, 3)
        cov = r @ np.diag(sd**2) @ r.T
        diameters, q = covariance_ellipsoid(cov, sigma=3.0)
        assert abs(np.linalg.norm(q) - 1.0) < 1e-12
        rot = matrix_from_quaternion(*q)
        # The ellipsoid (x/a)² + … = 1 of semi-axes 3σ, rotated, is the covariance's 3σ surface.
        rebuilt = rot @ np.diag((np.array(diameters) / 6.0) ** 2) @ rot.T
        np.testing.assert_allclose(rebuilt, cov, atol=1e-12 * 1e4 * cov.max())
        np.testing.assert_allclose(sorted(diameters), sorted(6.0 * sd), rtol=1e-9)


def test_quaternion_from_matrix_round_trips_every_branch() -> None:
    rng = np.random.default_rng(3)
    cases = [np.eye(3), np.diag([1.0, -1.0, -1.0]), np.diag([-1.0, 1.0, -1.0]), np.diag([-1.0, -1.0, 1.0])]
    for _ in range(100):
        r, _ = np.linalg.qr(rng.normal(size=(3, 3)))
        cases.append(r if np.linalg.det(r) > 0 else -r)
    for r in cases:
        np.testing.assert_allclose(matrix_from_quaternion(*quaternion_from_matrix(r)), r, atol=1e-12)


def test_covariance_ellipsoid_refuses_bad_matrices() -> None:
    with pytest.raises(InputError, match="3 × 3"):
        covariance_ellipsoid(np.eye(2))
    with pytest.raises(InputError, match="finite"):
        covariance_ellipsoid(np.full((3, 3), np.nan))
    with pytest.raises(InputError, match="symmetric"):
        covariance_ellipsoid(np.array([[1.0, 0.5, 0], [0, 1, 0], [0, 0, 1]]))
    with pytest.raises(InputError, match="positive semi-definite"):
        covariance_ellipsoid(np.diag([1.0, -0.5, 1.0]))


def test_trail_keeps_the_newest_points_one_per_step() -> None:
    t = Trail(max_points=5, min_step=5e-4)
    for i in range(20):
        t.add([i * 1e-3, 0.0])
        t.add([i * 1e-3 + 2e-4, 0.0])  # closer than min_step to the last kept point: ignored
    pts = t.points()
    assert pts.shape == (5, 3)
    np.testing.assert_allclose(pts[:, 0], np.arange(15, 20) * 1e-3)
    with pytest.raises(InputError, match="finite"):
        t.add([np.nan, 0.0])
    with pytest.raises(InputError, match="max_points"):
        Trail(max_points=1)


def test_shape_scene_draws_outline_closed_and_one_force_arrow_per_finger() -> None:
    ang = np.linspace(0, 2 * np.pi, 36, endpoint=False)
    ring = 0.05 * np.column_stack([np.cos(ang), np.sin(ang)])
    forces = np.zeros((36, 2))
    forces[3] = [2.0, 0.0]
    g = {(x.ns, x.id): x for x in shape_scene(ring, 1.1 * ring, ring[::2], ring, forces, force_scale=0.01)}
    outline = g[("object", 0)]
    assert outline.kind == "line_strip" and len(outline.points) == 37
    np.testing.assert_array_equal(outline.points[0], outline.points[-1])
    assert np.all(outline.points[:, 2] == 0.0)
    assert len(g[("desired_contacts", 0)].points) == 18
    arrows = [x for x in g.values() if x.ns == "finger_forces"]
    assert len(arrows) == 36
    np.testing.assert_allclose(g[("finger_forces", 3)].points[1] - g[("finger_forces", 3)].points[0], [0.02, 0, 0])
    np.testing.assert_allclose(g[("finger_forces", 0)].points[1], g[("finger_forces", 0)].points[0])  # no force
    with pytest.raises(InputError, match="finger forces: 2 for 36"):
        shape_scene(ring, fingers=ring, forces=forces[:2])


def test_target_scene_push_arrows_are_unit_directions_scaled() -> None:
    c = np.array([[0.05, 0.0], [0.0, 0.05], [-0.05, 0.0]])
    d = np.array([[-2.0, 0.0], [0.0, -0.5], [1.0, 0.0]])
    g = target_scene([0.0, 0.0], np.array([[0, 0], [1e-3, 1e-3]]), [0.012, 0.009], [1e-3, 1e-3], c, d,
                     push_length=0.01)
    arrows = sorted((x for x in g if x.ns == "push_directions"), key=lambda x: x.id)
    for a, ci, di in zip(arrows, c, d, strict=True):
        np.testing.assert_allclose(a.points[1, :2] - ci, 0.01 * di / np.linalg.norm(di))
    assert {x.ns for x in g} >= {"target_point", "target_path", "goal", "reference", "contacts"}
    assert not [x for x in target_scene([0, 0], path=np.zeros((1, 2))) if x.ns == "target_path"]  # 1 point: no line


def test_needle_scene_places_the_covariance_ellipsoid_on_the_estimate() -> None:
    cov = np.diag([1e-6, 4e-6, 9e-6])
    g = {x.ns: x for x in needle_scene({"truth": [0, 0, 0.05], "measured": None, "estimate": [0.001, 0, 0.05]},
                                        {"truth": np.array([[0, 0, 0], [0, 0, 0.05]])}, [0, 0.01, 0.1], cov)}
    assert "tip_measured" not in g and "path_truth" in g and "needle_target" in g
    ell = g["estimate_covariance"]
    assert ell.kind == "sphere"
    np.testing.assert_allclose(ell.pose[:3], [0.001, 0, 0.05])
    np.testing.assert_allclose(sorted(ell.scale), [6e-3, 12e-3, 18e-3], rtol=1e-9)


def test_task_values_are_distances_and_the_pose_nees() -> None:
    from pliant_core.needle.ekf import pose_error
    from pliant_core.viz import TASK_VALUES, needle_values, target_values

    v = target_values([0.0, 0.0], [0.003, 0.004], None)
    assert v[0] == pytest.approx(0.005) and np.isnan(v[1]) and len(v) == len(TASK_VALUES["target"])
    truth, est = np.eye(4), np.eye(4)
    est[:3, 3] = [0.001, 0.0, 0.0]
    cov = np.diag([1e-6] * 3 + [1e-4] * 3)
    d_est, d_true, err, value = needle_values(truth, est, cov, [0.0, 0.0, 0.002])
    assert d_true == pytest.approx(0.002) and d_est == pytest.approx(np.sqrt(5) * 1e-3) and err == pytest.approx(1e-3)
    e = pose_error(truth, est)
    assert value == pytest.approx(float(e @ np.linalg.solve(cov, e))) and value == pytest.approx(1.0, rel=1e-6)
    assert np.isnan(needle_values(truth, est, np.zeros((6, 6)), None)[3])  # singular: no NEES, no error
    assert np.isnan(needle_values(None, est, cov, None)[1])
