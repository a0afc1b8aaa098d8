"""The example third-party backend: found through its entry point, its own parameters
declared by the node, and its poses published by an unchanged magnetic_tracker."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import PoseStamped

from pliant_core.errors import ConfigError
from pliant_drivers.registry import installed, load
from pliant_orchestrator.scenario import NodeSpec
from pliant_orchestrator.testing import Graph, contract_qos, run_cli


def csv_file(tmp_path: Path) -> Path:
    f = tmp_path / "tip.csv"
    f.write_text("x_mm,y_mm,z_mm\n1,2,3\n,,\n4,5,6\n", encoding="utf-8")
    return f


def test_example_backend_replays_its_file(tmp_path: Path) -> None:
    assert "example_csv" in installed("tracker")
    dev = load("tracker", "example_csv", {"csv_file": str(csv_file(tmp_path))})
    samples = [dev.sample(None) for _ in range(4)]
    assert [s.visible for s in samples] == [True, False, True, True]
    assert np.allclose(samples[0].position, [0.001, 0.002, 0.003]) and samples[3].frame == 4
    with pytest.raises(ConfigError, match="is not a file"):
        load("tracker", "example_csv", {"csv_file": str(tmp_path / "none.csv")})


@pytest.mark.graph
def test_magnetic_tracker_runs_the_example_backend_unchanged(graph: Graph, tmp_path: Path) -> None:
    poses = graph.collect(PoseStamped, "/tracker/pose", contract_qos("tracker_pose"))
    status = graph.collect(DiagnosticStatus, "/tracker/status", contract_qos("tracker_status"))
    graph.start(NodeSpec(name="magnetic_tracker", package="pliant_nodes", executable="magnetic_tracker",
                         parameters={"backend": "example_csv", "csv_file": str(csv_file(tmp_path))}))
    graph.wait_for(poses, 4, timeout_s=20)
    got = {(round(p.pose.position.x, 6), round(p.pose.position.z, 6)) for p in poses}
    assert got == {(0.001, 0.003), (0.004, 0.006)}
    assert any(s.level == DiagnosticStatus.WARN for s in status), "the empty row is 'not visible'"


@pytest.mark.graph
@pytest.mark.slow
def test_needle_scenario_runs_unchanged_with_the_ndi_dummy_tracker_and_never_moves(tmp_path: Path,
                                                                                   ros_domain: int) -> None:
    code, summary, out = run_cli("run", "needle_insertion", "--quiet", "--domain-id", str(ros_domain), "--run-dir",
                                 str(tmp_path / "run"), "--set", "magnetic_tracker.backend=ndi", "--set",
                                 "magnetic_tracker.tracker_type=dummy", "--duration", "6", "--no-expect")
    assert code == 0, out[-3000:]
    assert all(n["exit_code"] == 0 for n in summary["nodes"].values()), summary["nodes"]
    assert summary["metrics"]["insertion_length_m"] == 0.0, "no tracker data: the needle never moves"
    assert summary["contract"]["violations"] == [], "real backends, the same topics"
    log = (tmp_path / "run" / "logs" / "needle_controller.log").read_text()
    assert "Traceback" not in log
