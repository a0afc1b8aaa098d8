"""The needle graph through real DDS (six processes) reaches the target as the experiment mode
does, with a consistent EKF; an EKF, controller or tracker killed mid-insertion and respawned
never drives it blind (the fault suite)."""

from __future__ import annotations

import signal
from pathlib import Path

import pytest

from pliant_orchestrator.testing import Kill, node_pids, run_cli, run_with_kills, wait_until

pytestmark = [pytest.mark.graph, pytest.mark.slow]
KEYS = ("tip_error_m", "ekf_position_rmse_m", "ekf_orientation_rmse_rad", "insertion_length_m", "tracker_lost_fraction")


def test_needle_insertion_graph_agrees_with_experiment_mode(tmp_path: Path, ros_domain: int) -> None:
    code, graph, out = run_cli("run", "needle_insertion", "--domain-id", str(ros_domain), "--run-dir",
                              str(tmp_path / "graph"), "--quiet")
    assert code == 0, out[-3000:]
    code, exp, out = run_cli("experiment", "needle_insertion", "--run-dir", str(tmp_path / "exp"))
    assert code == 0, out[-3000:]
    assert len(graph["nodes"]) == 6
    assert graph["contract"]["violations"] == [] and graph["contract"]["endpoints_checked"] > 20
    # Should the filter's numbers fail, say what the nodes said (a loaded run once gave 0.98 mm).
    why = warnings_in(tmp_path / "graph" / "logs")
    for run in (graph, exp):
        m = run["metrics"]
        assert set(KEYS) <= set(m), f"missing {set(KEYS) - set(m)}"
        assert m["tip_error_m"] < 1.5e-3
        assert m["ekf_position_rmse_m"] < 0.4e-3, (m, why)
        # Roll is seen only through the bending; 0.012 rad in experiment mode, 0.013-0.04 rad
        # through DDS (also with two busy processes beside it), once the EKF waits for the
        # joint states covering each pose (it had been 0.1-1.1 rad when it did not).
        assert m["ekf_orientation_rmse_rad"] < 0.1, (m, why)
        assert 0.07 < m["insertion_length_m"] < 0.09, "the target is 80 mm deep"
        assert 2.0 < m["nees_mean"] < 15.0, (m, why)
        assert {"needle_path.png", "needle_error.png", "needle_trace.npz"} <= set(run["artefacts"])
    # The tracker samples at its 40 Hz on the actuator's 10 ms steps (it took every other
    # sample, 20 Hz, when it kept one per whole period): the filter takes them all but the lost.
    g = graph["metrics"]
    seen = 40.0 * (1.0 - g["tracker_lost_fraction"]) * g["insertion_length_m"] / 0.005  # 5 mm/s insertion
    assert g["ekf_accepted"] > 0.8 * seen, (g["ekf_accepted"], seen, why)
    # Every estimate had truth around its stamp: none was left out of the errors above.
    assert graph["metrics"]["ekf_estimates_unjudged"] <= 5, why
    assert exp["metrics"]["tip_error_open_loop_m"] > 2 * exp["metrics"]["tip_error_m"]
    # The controller's stop message is its estimate; the truth is said beside it (it was not).
    assert "by the estimate" in graph["reason"] and "true tip" in graph["reason"], graph["reason"]
    assert "true tip" in out
    assert abs(graph["metrics"]["insertion_length_m"] - exp["metrics"]["insertion_length_m"]) < 3e-3


def warnings_in(logs: Path, keep: int = 30) -> str:
    """The last ``keep`` warnings and errors of the EKF, controller and monitor logs."""
    lines = []
    for name in ("needle_ekf", "needle_controller", "needle_monitor", "magnetic_tracker"):
        f = logs / f"{name}.log"
        if f.exists():
            lines += [f"{name}: {ln}" for ln in f.read_text().splitlines() if "WARN" in ln or "ERROR" in ln]
    return "\n".join(lines[-keep:])


def depth_of(line: str) -> float | None:
    """The insertion depth a console progress line reports, m."""
    if "insertion_length_m=" not in line:
        return None
    return float(line.rsplit("insertion_length_m=", 1)[1].split()[0])


def run_killing(tmp_path: Path, ros_domain: int, executable: str, at_depth: float) -> tuple[dict, float, str]:
    """needle_insertion with ``executable`` respawned after a SIGKILL once the needle is
    ``at_depth`` m in: (summary, depth at the kill, console output)."""
    kill = Kill(executable, lambda line: (depth_of(line) or 0.0) >= at_depth)
    code, summary, out = run_with_kills(tmp_path, ros_domain, "needle_insertion", [kill])
    assert code == 0, out[-3000:]
    killed_at = depth_of(kill.line)
    assert killed_at is not None
    run_dir = tmp_path / "run"
    killed = summary["nodes"][executable]
    assert killed["restarts"] == 1 and killed["exit_codes"][0] == -signal.SIGKILL
    assert all(n["exit_code"] == 0 for n in summary["nodes"].values()), summary["nodes"]
    assert summary["metrics"]["tip_error_m"] < 1e-3 and summary["metrics"]["reached"] == 1.0
    assert "UDPv4 only after a crash" in (run_dir / "logs" / f"{executable}.log").read_text()
    assert wait_until(lambda: not node_pids(executable, ros_domain), 10)
    return summary, killed_at, out


def test_a_respawned_ekf_reacquires_the_tip_and_the_needle_waits_for_it(tmp_path: Path, ros_domain: int) -> None:
    # The respawned filter starts at the entry pose, 30 mm behind the tip: it once gated out
    # every later pose and the needle went on blind to 44.7 mm from the target, "OK".
    summary, _, _ = run_killing(tmp_path, ros_domain, "needle_ekf", 0.025)
    assert summary["metrics"]["ekf_reinitialized"] >= 1, "the new filter re-initialised on the measurements"
    # Its noise estimate once learnt its own 2 mm start uncertainty (σ̂ at the 0.05 mm floor):
    # NEES 16–84 and a 1.09 mm miss; 5.5–11.7 in 8 runs with two busy loops since.
    assert summary["metrics"]["nees_mean"] < 25.0, summary["metrics"]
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

