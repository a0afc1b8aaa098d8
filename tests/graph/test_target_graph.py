"""The target-point task through real DDS: five processes (simulator, planner, one controller
per finger) reach the goal, never pull, keep every observer passive under the passivity
controller, and agree with experiment mode."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from pliant_core.target_point.task import TargetTrace
from pliant_orchestrator.testing import run_cli

pytestmark = [pytest.mark.graph, pytest.mark.slow]
ROOT = Path(__file__).resolve().parents[2]
KEYS = ("target_error_final_m", "time_to_1mm_s", "min_observer_energy_j", "peak_finger_force_n", "max_pull_force_n")


def held_warnings(run_dir: Path) -> list[str]:
    """The finger controllers' "integral held" warnings of a graph run (its logs)."""
    return [line.strip()[-160:] for log in sorted((run_dir / "logs").glob("finger_*.log"))
            for line in log.read_text(errors="replace").splitlines() if "integral held" in line]


@pytest.mark.parametrize("scenario", ["target_point", "target_point_passivity"])
def test_target_task_graph_agrees_with_experiment_mode(scenario: str, tmp_path: Path, ros_domain: int) -> None:
    code, graph, out = run_cli("run", scenario, "--domain-id", str(ros_domain), "--run-dir", str(tmp_path / "graph"),
                              "--quiet")
    assert code == 0, out[-3000:]
    code, exp, out = run_cli("experiment", scenario, "--run-dir", str(tmp_path / "exp"))
    assert code == 0, out[-3000:]
    assert len(graph["nodes"]) == 5
    assert graph["contract"]["violations"] == [] and graph["contract"]["endpoints_checked"] > 20
    held = held_warnings(tmp_path / "graph")
    for label, run in (("graph", graph), ("experiment", exp)):
        m = run["metrics"]
        why = f"{label} run; controllers' integral-held warnings: {held or 'none'}"
        assert set(KEYS) <= set(m), f"missing metrics: {set(KEYS) - set(m)}"
        assert m["target_error_final_m"] < 0.5e-3, why
        assert m["max_pull_force_n"] == 0.0, why
        assert 0.0 < m["peak_finger_force_n"] <= 10.0, why
        if scenario == "target_point_passivity":
            assert m["min_observer_energy_j"] >= -1e-9, why
        else:
            assert m["min_observer_energy_j"] < -1e-4, f"under PI the observers go negative ({why})"
        assert {"target_path.png", "finger_forces.png", "observer_energies.png", "target_trace.npz"} <= set(
            run["artefacts"])
    assert all(e["ok"] for e in graph["expectations"]) and all(e["ok"] for e in exp["expectations"])
    assert graph["metrics"]["sim_real_time_factor"] > 0.9, "free-running at 1.0x"
    # Stated tolerances between the asynchronous DDS graph and the stepped run.
    g, e = graph["metrics"], exp["metrics"]
    assert abs(g["time_to_1mm_s"] - e["time_to_1mm_s"]) < 5.0, "the DDS loop converges later under load"
    assert abs(g["peak_finger_force_n"] - e["peak_finger_force_n"]) < 3.0, "DDS delays make the pushes rougher"
    trace = TargetTrace.load(tmp_path / "graph" / "target_trace.npz")
    assert sorted(trace.ports) == [0, 1, 2], "every finger's port reached the planner"
    forces = np.concatenate([np.asarray(v)[:, 3] for v in trace.ports.values()])
    assert forces.min() >= 0.0, "every published command is a push"
