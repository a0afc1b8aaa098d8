"""The needle graph through real DDS (six processes) reaches the target as the experiment mode
does, with a consistent EKF; an EKF, controller or tracker killed mid-insertion and respawned
never drives it blind (the fault suite)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from pliant_orchestrator.testing import run_cli, wait_until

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


def node_pids(executable: str, domain: int) -> list[int]:
    """Processes of a node executable on this ROS domain (by their environment)."""
    pids = []
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            cmd = (d / "cmdline").read_bytes().split(b"\0")
            env = (d / "environ").read_bytes().split(b"\0")
        except OSError:
            continue
        if f"pliant_nodes.{executable}:main".encode() in cmd and f"ROS_DOMAIN_ID={domain}".encode() in env:
            pids.append(int(d.name))
    return pids


def run_killing(tmp_path: Path, ros_domain: int, executable: str, at_depth: float) -> tuple[dict, float, str]:
    """needle_insertion with ``executable`` respawned after a SIGKILL once the needle is
    ``at_depth`` m in: (summary, depth at the kill, console output)."""
    scenario = yaml.safe_load((ROOT / "config" / "scenarios" / "needle_insertion.yaml").read_text())
    for node in scenario["nodes"]:
        node["params_files"] = [str(ROOT / "config" / f) for f in node.get("params_files", [])]
        if node["executable"] == executable:
            node.update(respawn=True, respawn_delay_s=0.2)
    path = tmp_path / "needle_respawn.yaml"
    path.write_text(yaml.safe_dump(scenario))
    run_dir = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "-m", "pliant_orchestrator.cli", "run", str(path), "--domain-id",
                             str(ros_domain), "--run-dir", str(run_dir)], cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    lines: list[str] = []
    killed_at = None
    try:
        assert proc.stdout is not None
        for line in proc.stdout:
            lines.append(line)
            if killed_at is None and "insertion_length_m=" in line:
                depth = float(line.rsplit("insertion_length_m=", 1)[1].split()[0])
                if depth >= at_depth:
                    pids = node_pids(executable, ros_domain)
                    assert len(pids) == 1, f"one {executable} on domain {ros_domain}: {pids}"
                    os.kill(pids[0], signal.SIGKILL)
                    killed_at = depth
        assert proc.wait(timeout=600) == 0, "".join(lines)[-3000:]
    finally:
        if proc.poll() is None:
            proc.kill()
    assert killed_at is not None, "".join(lines)[-3000:]
    summary = json.loads((run_dir / "summary.json").read_text())
    killed = summary["nodes"][executable]
    assert killed["restarts"] == 1 and killed["exit_codes"][0] == -signal.SIGKILL
    assert all(n["exit_code"] == 0 for n in summary["nodes"].values()), summary["nodes"]
    assert summary["metrics"]["tip_error_m"] < 1e-3 and summary["metrics"]["reached"] == 1.0
    assert "UDPv4 only after a crash" in (run_dir / "logs" / f"{executable}.log").read_text()
    assert wait_until(lambda: not node_pids(executable, ros_domain), 10)
    return summary, killed_at, "".join(lines)


def test_a_respawned_ekf_reacquires_the_tip_and_the_needle_waits_for_it(tmp_path: Path, ros_domain: int) -> None:
    # The respawned filter starts at the entry pose, 30 mm behind the tip: it once gated out
    # every later pose and the needle went on blind to 44.7 mm from the target, "OK".
    summary, _, _ = run_killing(tmp_path, ros_domain, "needle_ekf", 0.025)
    assert summary["metrics"]["ekf_reinitialized"] >= 1, "the new filter re-initialised on the measurements"
    log = (tmp_path / "run" / "logs" / "needle_ekf.log").read_text()
    assert log.index("re-initialised on the measurement") < log.rindex("track confirmed")
    # While the new filter was not confirmed there was no estimate: the controller held the needle.
    assert "needle stopped" in (tmp_path / "run" / "logs" / "needle_controller.log").read_text()


@pytest.mark.parametrize("executable", ["needle_controller", "magnetic_tracker"])
def test_a_respawned_controller_or_tracker_still_reaches_the_target(executable: str, tmp_path: Path,
                                                                     ros_domain: int) -> None:
    """Fault suite: the stage stops on the lost commands (command timeout) or on the stale
    estimate (no tracker data), and the run goes on once the node is back."""
    summary, killed_at, _ = run_killing(tmp_path, ros_domain, executable, 0.03)
    assert killed_at >= 0.03
    assert 0.07 < summary["metrics"]["insertion_length_m"] < 0.09, "never driven on blind past the target"

