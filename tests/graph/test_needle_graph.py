"""The needle graph through real DDS (six processes) reaches the target as the experiment mode
does, with a consistent EKF."""

from __future__ import annotations

from pathlib import Path

import pytest

from pliant_orchestrator.testing import run_cli

pytestmark = [pytest.mark.graph, pytest.mark.slow]
ROOT = Path(__file__).resolve().parents[2]
KEYS = ("tip_error_m", "ekf_position_rmse_m", "ekf_orientation_rmse_rad", "insertion_length_m")




def test_needle_insertion_graph_agrees_with_experiment_mode(tmp_path: Path, ros_domain: int) -> None:
    code, graph, out = run_cli("run", "needle_insertion", "--domain-id", str(ros_domain), "--run-dir",
                              str(tmp_path / "graph"), "--quiet")
    assert code == 0, out[-3000:]
    code, exp, out = run_cli("experiment", "needle_insertion", "--run-dir", str(tmp_path / "exp"))
    assert code == 0, out[-3000:]
    assert len(graph["nodes"]) == 6
    assert graph["contract"]["violations"] == [] and graph["contract"]["endpoints_checked"] > 20
    for run in (graph, exp):
        m = run["metrics"]
        assert set(KEYS) <= set(m), f"missing {set(KEYS) - set(m)}"
        assert m["tip_error_m"] < 1.5e-3
        assert m["ekf_position_rmse_m"] < 0.4e-3
        # Roll is seen only through the bending; 0.012 rad in experiment mode, 0.013-0.04 rad
        # through DDS (also with two busy processes beside it), once the EKF waits for the
        # joint states covering each pose (it had been 0.1-1.1 rad when it did not).
        assert m["ekf_orientation_rmse_rad"] < 0.1
        assert 0.07 < m["insertion_length_m"] < 0.09, "the target is 80 mm deep"
        assert 2.0 < m["nees_mean"] < 15.0
        assert {"needle_path.png", "needle_error.png", "needle_trace.npz"} <= set(run["artefacts"])
    assert exp["metrics"]["tip_error_open_loop_m"] > 2 * exp["metrics"]["tip_error_m"]
    assert abs(graph["metrics"]["insertion_length_m"] - exp["metrics"]["insertion_length_m"]) < 3e-3
