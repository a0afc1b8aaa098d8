"""Fault suite for the deformable-object graphs: the simulator, the planner and a finger
controller SIGKILLed mid-task with respawn on. Each respawned node resumes from its checkpoint
(the world, the plan and the metrics so far) or from the live data, so the run still meets its
expectations and its metrics span the whole run. Before: a respawned simulator sat paused at
sim time 0 until the 600 s timeout; a respawned target planner planned again from the displaced
object, re-placed the fingers mid-motion and stalled; a respawned shape planner reported its
run from the restart (initial error 1.4e-6 m instead of 7.1e-3 m)."""

from __future__ import annotations

import signal
from collections.abc import Callable
from pathlib import Path

import pytest

from pliant_orchestrator.testing import Kill, run_with_kills

pytestmark = [pytest.mark.graph, pytest.mark.slow]


def progress(key: str) -> Callable[[str], bool]:
    """A console progress line of the running task (it reports ``key``)."""
    return lambda line: line.startswith("[pliant] t=") and f"{key}=" in line


def run_killed(tmp_path: Path, domain: int, scenario: str, kills: list[Kill], override: str) -> tuple[dict, Path]:
    """Run ``scenario`` with ``kills``; assert it met its goals with each killed node respawned
    once and every node ending cleanly; (summary, run directory)."""
    code, summary, out = run_with_kills(tmp_path, domain, scenario, kills, (override,))
    assert code == 0 and summary["ok"], out[-4000:]
    assert all(e["ok"] for e in summary["expectations"]), summary["expectations"]
    for k in kills:
        node = summary["nodes"][k.label]
        assert node["restarts"] == 1 and node["exit_codes"][0] == -signal.SIGKILL, (k.label, node)
    assert all(n["exit_code"] == 0 for n in summary["nodes"].values()), summary["nodes"]
    run_dir = tmp_path / "run"
    for log in (run_dir / "logs").glob("*.log"):
        assert "Traceback" not in log.read_text(), log.name
    return summary, run_dir


def test_shape_run_survives_its_simulator_planner_and_controller_killed(tmp_path: Path, ros_domain: int) -> None:
    kills = [Kill("deformable_sim", progress("rms_error_m")), Kill("shape_planner", progress("rms_error_m")),
             Kill("finger_controller", progress("rms_error_m"))]
    summary, run_dir = run_killed(tmp_path, ros_domain, "shape_ellipse", kills, "shape_planner.task_duration_s=14")
    m = summary["metrics"]
    # The whole run's metrics, not the respawned planner's: a clean run starts 7.1 mm off and
    # its fingers travel 0.34-0.36 m (the outages count as straight lines).
    assert m["rms_error_initial_m"] > 5e-3 and m["finger_travel_m"] > 0.2, m
    assert "resumed the world from its checkpoint" in (run_dir / "logs" / "deformable_sim.log").read_text()
    assert "resumed the run from its checkpoint" in (run_dir / "logs" / "shape_planner.log").read_text()


def test_target_run_survives_its_simulator_controller_and_planner_killed(tmp_path: Path, ros_domain: int) -> None:
    # 16 s of task, not the shipped 6: while the simulator has not yet named a respawned
    # controller's publisher (1-6 s here, under load) it holds every finger, and the other two
    # controllers' integrators go on meanwhile; a loaded run with 12 s ended at 0.51 mm, still
    # converging (0.86 mm 2 s before).
    kills = [Kill("deformable_sim", progress("target_error_m")),
             Kill("target_finger_controller", progress("target_error_m"), namespace="finger_1",
                  node="finger_controller"),
             Kill("target_planner", progress("target_error_m"))]
    _, run_dir = run_killed(tmp_path, ros_domain, "target_point", kills, "target_planner.task_duration_s=16")
    planner_log = (run_dir / "logs" / "target_planner.log").read_text()
    assert "resumed the task from its checkpoint: same plan, motion started" in planner_log
    assert planner_log.count("placing the fingers") == 1, "the fingers were placed once"
    assert "fingers already placed" in (run_dir / "logs" / "deformable_sim.log").read_text()
    # The respawned controller took the other two's integral (its checkpoint was seconds old).
    assert "joined the other fingers' law (peers)" in (run_dir / "logs" / "finger_1.finger_controller.log").read_text()
