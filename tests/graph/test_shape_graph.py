"""Shape control through real DDS: the orchestrated graph agrees with experiment mode, and one
controller process per finger works as well as one for all."""

from __future__ import annotations

from pathlib import Path

import pytest

from pliant_orchestrator.testing import run_cli

pytestmark = [pytest.mark.graph, pytest.mark.slow]
ROOT = Path(__file__).resolve().parents[2]
# Half real time: on a shared 2-core machine the DDS loop's latency in sim time halves too.
SHORT = ["--set", "shape_planner.task_duration_s=6.0"]
SLOW = ["--set", "deformable_sim.real_time_factor=0.5"]




def test_orchestrated_shape_run_agrees_with_experiment_mode(tmp_path: Path, ros_domain: int) -> None:
    code, graph, out = run_cli("run", "shape_ellipse", "--domain-id", str(ros_domain), "--run-dir",
                              str(tmp_path / "graph"), "--quiet", *SHORT, *SLOW)
    assert code == 0, out[-3000:]
    assert graph["contract"]["violations"] == [] and graph["contract"]["endpoints_checked"] > 20
    code, exp, out = run_cli("experiment", "shape_ellipse", "--run-dir", str(tmp_path / "exp"), *SHORT)
    assert code == 0, out[-3000:]
    g, e = graph["metrics"], exp["metrics"]
    for m in (g, e):
        assert m["rms_error_final_rel"] < 0.01
        assert m["peak_finger_force_n"] <= 10.0
        for key in ("rms_error_final_m", "rms_error_final_rel", "time_to_5pct_s", "time_to_1pct_s",
                    "peak_finger_force_n"):
            assert key in m
    # Stated tolerances between the DDS graph (latency, jitter, asynchronous start) and the lockstep run.
    assert abs(g["rms_error_initial_m"] - e["rms_error_initial_m"]) < 2e-4, "same object, same plan"
    assert abs(g["rms_error_final_m"] - e["rms_error_final_m"]) < 2e-4
    assert abs(g["time_to_1pct_s"] - e["time_to_1pct_s"]) < 2.0
    assert abs(g["peak_finger_force_n"] - e["peak_finger_force_n"]) < 0.5
    for run in (graph, exp):
        assert {"shapes.png", "rms_error.png", "shape_trace.npz"} <= set(run["artefacts"])


def test_one_controller_process_per_finger(tmp_path: Path, ros_domain: int) -> None:
    # Eight Python processes on two cores: the sim waits for every finger's command (lockstep,
    # scenario file), so a loaded machine makes the run slower, not the loop worse.
    code, summary, out = run_cli("run", "shape_ellipse_per_finger", "--domain-id", str(ros_domain), "--run-dir",
                                str(tmp_path / "run"), "--quiet", "--set", "shape_planner.task_duration_s=6.0",
                                timeout=600)
    assert code == 0, out[-3000:]
    assert len(summary["nodes"]) == 8
    assert summary["contract"]["violations"] == [], "namespaced controllers keep the contract"
    assert summary["metrics"]["rms_error_final_rel"] < 0.01
