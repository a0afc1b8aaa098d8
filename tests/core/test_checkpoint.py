"""Checkpoints: a respawned node carries on its run (state round trips exactly, another
run's or a damaged file is refused with the reason, a write killed midway leaves the old one)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from pliant_core import checkpoint
from pliant_core.deformable import disc_mesh
from pliant_core.deformable.statics import StaticModel
from pliant_core.shape.curves import curve_from_config
from pliant_core.shape.metrics import ShapeMetrics
from pliant_core.shape.planners import EstimationPlanner, OptimizationPlanner, ShortestDistancePlanner
from pliant_core.shape.trace import ShapeTrace

CIRCLE = disc_mesh(0.05, 36).boundary
ELLIPSE = curve_from_config({"kind": "ellipse", "a": 0.06, "b": 0.04})


def test_round_trip_and_refusals(tmp_path: Path) -> None:
    path = checkpoint.path_for(tmp_path, "/finger_0/finger_controller")
    assert path == tmp_path / "checkpoints" / "finger_0.finger_controller.npz"
    state = {"a": np.arange(6.0).reshape(3, 2), "t0": 1.25, "label": "shape"}
    checkpoint.save(path, "run-1", state)
    got, why = checkpoint.load(path, "run-1")
    assert why == "" and got is not None
    assert np.array_equal(got["a"], state["a"]) and float(got["t0"]) == 1.25 and str(got["label"]) == "shape"
    assert checkpoint.load(path, "run-2") == (None, "checkpoint finger_0.finger_controller.npz is from run "
                                                     "'run-1', not 'run-2'")
    assert checkpoint.load(tmp_path / "none.npz", "run-1") == (None, "no checkpoint")
    path.write_bytes(b"PK\x03\x04 not a zip")
    got, why = checkpoint.load(path, "run-1")
    assert got is None and "unreadable" in why
    with pytest.raises(ValueError, match="may not start with '__'"):
        checkpoint.save(path, "run-1", {"__run_id__": 1})


def test_a_write_killed_midway_leaves_the_last_checkpoint(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    path = tmp_path / "c.npz"
    checkpoint.save(path, "r", {"x": np.ones(3)})

    def killed(*_a: object, **_k: object) -> None:
        raise OSError("killed while writing")

    monkeypatch.setattr(os, "replace", killed)
    with pytest.raises(OSError):
        checkpoint.save(path, "r", {"x": np.zeros(3)})
    got, _ = checkpoint.load(path, "r")
    assert got is not None and np.array_equal(got["x"], np.ones(3))


def _roundtrip(state: dict) -> dict:
    """Through a real file, as a respawned process sees it."""
    import tempfile

    with tempfile.TemporaryDirectory() as d:
        p = checkpoint.save(Path(d) / "s.npz", "r", state)
        got, why = checkpoint.load(p, "r")
    assert got is not None, why
    return got


@pytest.mark.parametrize("kind", ["optimization", "shortest_distance", "estimation"])
def test_a_restored_planner_plans_as_the_original_would(kind: str) -> None:
    def make() -> OptimizationPlanner | ShortestDistancePlanner | EstimationPlanner:
        if kind == "optimization":
            return OptimizationPlanner(ELLIPSE, stiffness=50.0)
        if kind == "shortest_distance":
            return ShortestDistancePlanner(ELLIPSE)
        return EstimationPlanner(ELLIPSE, StaticModel(disc_mesh(0.05, 36), 50.0, list(range(36))))

    first = make()
    rng = np.random.default_rng(7)
    contacts = CIRCLE.copy()
    for _ in range(3):  # the plan is made from the first contacts; the estimator learns on the way
        contacts = contacts + rng.normal(scale=2e-4, size=contacts.shape)
        first.plan(contacts, None)
    restored = make()
    restored.restore(checkpoint.sub(_roundtrip(checkpoint.nest("planner", first.state())), "planner"))
    moved = contacts + 0.003  # the object has deformed since: a fresh planner would plan elsewhere
    assert np.array_equal(restored.plan(moved, None), first.plan(moved, None))
    if kind != "estimation":
        assert np.abs(make().plan(moved, None) - first.plan(moved, None)).max() > 1e-4
    with pytest.raises(ValueError, match="checkpoint"):
        make().restore({"targets": np.zeros(3), "params": np.zeros(3), "J": np.zeros((2, 2))})


def test_metrics_and_trace_resume_where_they_were() -> None:
    m = ShapeMetrics(0.05)
    rng = np.random.default_rng(3)
    desired = CIRCLE * 1.1
    for k in range(5):
        m.update(0.1 * k, CIRCLE + rng.normal(scale=1e-3, size=CIRCLE.shape), desired, np.ones((36, 2)))
    resumed = ShapeMetrics.from_state(_roundtrip(m.state()))
    later = CIRCLE + 2e-3
    assert m.update(0.5, later, desired) == resumed.update(0.5, later, desired)
    a, b = m.summary(), resumed.summary()
    assert a.keys() == b.keys() and all(np.isclose(a[k], b[k], rtol=0, atol=0, equal_nan=True) for k in a)
    with pytest.raises(ValueError, match="4 times, 6 RMS"):
        ShapeMetrics.from_state({**m.state(), "t": np.zeros(4)})
    tr = ShapeTrace("shape", ELLIPSE.vertices, CIRCLE, t=[0.0, 0.1], rms=[1e-3, 5e-4])
    back = ShapeTrace.from_state(_roundtrip(tr.state()))
    assert back.label == "shape" and back.t == tr.t and np.array_equal(back.boundary_initial, CIRCLE)


def test_a_restored_simulator_goes_on_from_the_snapshot_with_its_fingers_holding() -> None:
    from pliant_core.deformable.config import build_simulator, replace_fingers

    params = {"finger_mode": "pushing", "n_fingers": 0, "dt": 0.002}
    sim = replace_fingers(build_simulator(params), params, [3, 20, 23])
    sim.set_forces([0, 1, 2], np.array([[0.5, 0.0], [0.0, 0.5], [-0.3, 0.2]]))
    sim.step(200)
    snap = _roundtrip(sim.snapshot())
    fresh = build_simulator(params)
    with pytest.raises(ValueError, match=r"snapshot fingers at \[3, 20, 23\]"):
        fresh.restore(snap)
    again = replace_fingers(fresh, params, [3, 20, 23])
    again.restore(snap, t=sim.state.t + 1.5)
    assert np.array_equal(again.state.xv, sim.state.xv) and again.state.t == pytest.approx(sim.state.t + 1.5)
    assert again.state.held.all() and not again.state.force_mode.any(), "holding, no force carried over"
    before = again.finger_positions().copy()
    again.step(500)
    assert np.abs(again.finger_positions() - before).max() < 1e-3, "no finger runs off on the old forces"
    with pytest.raises(ValueError, match="shape"):
        again.restore({**snap, "q": np.zeros(3)})
