"""The orchestrator end to end: real node processes, real DDS, each test on its own domain."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
from pathlib import Path
from typing import Any

import pytest
import yaml

from pliant_orchestrator.testing import Graph, pids_alive, processes_with_env, wait_until

pytestmark = pytest.mark.graph
ROOT = Path(__file__).resolve().parents[2]


def probe(name: str, **params: Any) -> dict[str, Any]:
    extra = {k: params.pop(k) for k in ("required", "respawn", "respawn_max", "respawn_delay_s", "namespace")
             if k in params}
    return {"name": name, "package": "pliant_nodes", "executable": "pliant_probe", "parameters": params, **extra}


class Run:
    """``pliant run`` as a child process, its output read line by line as it comes."""

    def __init__(self, tmp: Path, domain: int, scenario: dict[str, Any], *extra: str) -> None:
        self.path = tmp / "scenario.yaml"
        self.path.write_text(yaml.safe_dump(scenario))
        self.run_dir = tmp / "run"
        self.lines: list[str] = []
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "pliant_orchestrator.cli", "run", str(self.path), "--domain-id", str(domain),
             "--run-dir", str(self.run_dir), *extra],
            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=ROOT,
        )
        self._t = threading.Thread(target=self._read, daemon=True)
        self._t.start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self.lines.append(line.rstrip("\n"))

    def wait_line(self, text: str, timeout_s: float = 30.0) -> None:
        assert wait_until(lambda: any(text in line for line in self.lines), timeout_s), (
            f"{text!r} not printed within {timeout_s} s:\n" + "\n".join(self.lines))

    def finish(self, timeout_s: float = 60.0) -> tuple[int, dict[str, Any]]:
        code = self.proc.wait(timeout=timeout_s)
        self._t.join(timeout=5)
        summary = json.loads((self.run_dir / "summary.json").read_text())
        return code, summary

    def output(self) -> str:
        return "\n".join(self.lines)


def all_pids(summary: dict[str, Any]) -> list[int]:
    return [pid for n in summary["nodes"].values() for pid in n["pids"]]


def test_run_to_completion_writes_summary_logs_and_metrics(tmp_path: Path, ros_domain: int) -> None:
    sc = {
        "name": "t_complete",
        "nodes": [probe("a", namespace="x", rate_hz=20.0, complete_after_s=1.0),
                  probe("b", rate_hz=5.0)],
        "ready": {"topics": ["probe_heartbeat"], "timeout_s": 30},
        "end": {"on_complete": ["a"], "duration_s": 60},
        "progress_metric": "probe_beats",
    }
    run = Run(tmp_path, ros_domain, sc, "--set", "b.rate_hz=7.0")
    code, summary = run.finish()
    assert code == 0, run.output()
    assert summary["ok"] is True
    assert summary["reason"].startswith("complete: a: complete after")
    assert summary["metrics"]["probe_beats"] >= 15  # 1 s at 20 Hz
    assert set(summary["nodes"]) == {"x.a", "b"}  # keyed by namespace.name
    assert all(n["exit_code"] == 0 and n["restarts"] == 0 for n in summary["nodes"].values())
    out = run.output()
    assert "[x.a] " in out and "[b] " in out and "graph ready after" in out
    assert "/x/probe/heartbeat" in out and "/probe/heartbeat" in out
    assert "probe up, heartbeat at 7 Hz" in (run.run_dir / "logs" / "b.log").read_text()
    resolved = yaml.safe_load((run.run_dir / "params" / "b.yaml").read_text())
    assert resolved == {"/b": {"ros__parameters": {"rate_hz": 7.0}}}
    assert yaml.safe_load((run.run_dir / "scenario.yaml").read_text())["name"] == "t_complete"
    assert not pids_alive(all_pids(summary))
    assert summary["contract"]["violations"] == [] and summary["contract"]["endpoints_checked"] >= 4


def test_nodes_composed_into_a_container_run_supervised_as_one_process(tmp_path: Path, ros_domain: int) -> None:
    sc = {
        "name": "t_composed",
        "nodes": [{**probe("a", namespace="x", rate_hz=20.0, complete_after_s=1.0), "container": "box"},
                  {**probe("b", rate_hz=5.0), "container": "box"},
                  probe("c", rate_hz=5.0)],
        "ready": {"topics": ["probe_heartbeat"], "timeout_s": 30},
        "end": {"on_complete": ["a"], "duration_s": 60},
    }
    run = Run(tmp_path, ros_domain, sc, "--set", "b.rate_hz=7.0")
    code, summary = run.finish()
    assert code == 0, run.output()
    nodes = summary["nodes"]
    assert set(nodes) == {"x.a", "b", "c"}
    assert nodes["x.a"]["container"] == nodes["b"]["container"] == "box" and nodes["c"]["container"] is None
    assert nodes["x.a"]["pids"] == nodes["b"]["pids"] != nodes["c"]["pids"]  # one process for the two
    box = summary["containers"]["box"]
    assert box["nodes"] == ["x.a", "b"] and box["exit_code"] == 0 and box["log"] == "logs/box.log"
    log = (run.run_dir / "logs" / "box.log").read_text()
    assert "probe up, heartbeat at 20 Hz" in log and "probe up, heartbeat at 7 Hz" in log  # each its own parameters
    assert "/x/probe/heartbeat" in run.output() and "3 nodes in 2 processes" in run.output()
    assert summary["contract"]["violations"] == []
    assert not pids_alive(all_pids(summary))


def test_a_node_stopped_while_it_starts_exits_cleanly(tmp_path: Path, ros_domain: int) -> None:
    # A stop during the node's imports or first spin: the signal waits (blocked) and ends the
    # node as soon as it is up. Before, a SIGINT taken by Python's default handler during the
    # import was raised inside rclpy's executor wait later, which never returned (SIGKILL).
    import time

    env = {**os.environ, "ROS_DOMAIN_ID": str(ros_domain), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}

    def blocked(pid: int) -> bool:
        """The entry has blocked SIGINT and SIGTERM (bits 2 and 15 of SigBlk): our code runs."""
        try:
            status = Path(f"/proc/{pid}/status").read_text()
        except OSError:
            return False
        mask = int(next(line.split()[1] for line in status.splitlines() if line.startswith("SigBlk:")), 16)
        return bool(mask & (1 << 1)) and bool(mask & (1 << 14))

    # Each delay counts from the moment the entry blocked the signals: before that the
    # interpreter itself is starting (site imports, .pth files), outside any code of ours — a
    # signal there takes Python's default action; under load that window lasted over 0.15 s.
    for k, delay in enumerate((0.0, 0.1, 0.2, 0.3, 0.45, 0.75)):
        log = tmp_path / f"probe{k}.log"
        with log.open("w") as out:
            proc = subprocess.Popen([sys.executable, "-m", "pliant_orchestrator.entry", "pliant_nodes.probe:main",
                                     "--ros-args", "-r", f"__node:=early{k}"], stdout=out, stderr=subprocess.STDOUT,
                                    env=env, cwd=ROOT)
            assert wait_until(lambda p=proc: blocked(p.pid) or p.poll() is not None, 30), "the entry started"
            time.sleep(delay)
            proc.send_signal(signal.SIGINT if k % 2 == 0 else signal.SIGTERM)
            try:
                code = proc.wait(timeout=8.0)
            except subprocess.TimeoutExpired:
                proc.kill()
                raise AssertionError(f"probe stopped {delay} s after start still ran 8 s later") from None
        text = log.read_text()
        assert code == 0, f"stopped {delay} s after start: exit {code}\n{text}"
        assert "Traceback" not in text and "WARN" not in text, text


def test_a_run_that_misses_an_expectation_fails(tmp_path: Path, ros_domain: int) -> None:
    # The probe completes (its own status is OK); the scenario's goals decide the run.
    sc = {"name": "t_expect", "nodes": [probe("a", rate_hz=20.0, complete_after_s=1.0)],
          "end": {"on_complete": ["a"], "duration_s": 60},
          "expect": {"probe_beats": {"ge": 10, "lt": 5}, "never_reported_m": {"lt": 1.0}}}
    run = Run(tmp_path, ros_domain, sc)
    code, summary = run.finish()
    assert code == 1, run.output()
    assert summary["ok"] is False and summary["exit_code"] == 1
    assert summary["reason"].startswith("complete: a: complete after")
    assert "expectation(s) not met: " in summary["reason"] and "probe_beats < 5 (got " in summary["reason"]
    assert "never_reported_m < 1 (not reported)" in summary["reason"]
    by = {(e["metric"], e["op"]): e for e in summary["expectations"]}
    assert by[("probe_beats", "ge")]["ok"] is True and by[("probe_beats", "ge")]["value"] >= 10
    assert by[("probe_beats", "lt")]["ok"] is False
    assert by[("never_reported_m", "lt")] == {"metric": "never_reported_m", "op": "lt", "bound": 1.0,
                                              "value": None, "ok": False}
    assert "FAIL probe_beats < 5" in run.output() and "ok   probe_beats >= 10" in run.output()


def test_the_running_graph_is_checked_against_the_contract(tmp_path: Path, ros_domain: int) -> None:
    stray = {**probe("stray"), "remappings": {"probe/heartbeat": "/undeclared/heartbeat"}}
    run = Run(tmp_path, ros_domain, {"nodes": [probe("main"), stray], "end": {"duration_s": 1.0}})
    code, summary = run.finish()
    assert code == 0 and summary["ok"], "a contradiction is reported, it does not fail the run"
    assert summary["contract"]["violations"] == [
        "/stray publishes /undeclared/heartbeat (std_msgs/msg/Header), which the contract does not list"]
    assert "contract: /stray publishes /undeclared/heartbeat" in run.output()


def test_duration_end_and_non_required_node_exit(tmp_path: Path, ros_domain: int) -> None:
    sc = {
        "nodes": [probe("main"), probe("flaky", required=False, exit_after_s=0.3, exit_code=4)],
        "end": {"duration_s": 2.0},
    }
    run = Run(tmp_path, ros_domain, sc)
    code, summary = run.finish()
    assert code == 0, run.output()
    assert summary["reason"] == "duration reached (2 s wall)"
    assert summary["nodes"]["flaky"]["exit_code"] == 4
    assert "not required; run goes on" in run.output()


def test_respawn_with_backoff_then_required_exit_ends_the_run(tmp_path: Path, ros_domain: int) -> None:
    sc = {
        "nodes": [probe("main"),
                  probe("crashy", respawn=True, respawn_max=2, respawn_delay_s=0.1, exit_after_s=0.2, exit_code=3)],
        "end": {"duration_s": 60.0},
    }
    run = Run(tmp_path, ros_domain, sc)
    code, summary = run.finish()
    assert code == 1
    assert summary["ok"] is False
    assert summary["reason"] == "required node crashy exited with code 3 after 2 restart(s)"
    crashy = summary["nodes"]["crashy"]
    assert crashy["restarts"] == 2 and crashy["exit_codes"] == [3, 3, 3] and len(crashy["pids"]) == 3
    assert "respawn in 0.10 s" in run.output() and "respawn in 0.20 s" in run.output()  # backoff doubles
    assert not pids_alive(all_pids(summary))


def test_readiness_timeout_names_what_is_missing(tmp_path: Path, ros_domain: int) -> None:
    # The probe publishes its first heartbeat 10 s after it starts, so the topic stays silent.
    # (Whether the node itself is up within the 6 s depends on the machine: a fresh-clone CI
    # run with two busy loops beside it had not seen it yet — the message then names it too.)
    sc = {"nodes": [probe("slow", rate_hz=0.1)], "ready": {"topics": ["probe_heartbeat"], "timeout_s": 6},
          "end": {"duration_s": 5}}
    run = Run(tmp_path, ros_domain, sc)
    code, summary = run.finish()
    assert code == 1 and summary["ready_after_s"] is None
    reason = summary["reason"]
    assert reason.startswith("graph not ready after 6 s — "), reason
    assert reason.endswith("topics without messages: /probe/heartbeat (probe_heartbeat)"), reason
    assert reason in ("graph not ready after 6 s — topics without messages: /probe/heartbeat (probe_heartbeat)",
                      "graph not ready after 6 s — nodes not in the graph: /slow; "
                      "topics without messages: /probe/heartbeat (probe_heartbeat)")


def test_out_of_range_parameter_stops_the_node_with_a_clear_message(tmp_path: Path, ros_domain: int) -> None:
    run = Run(tmp_path, ros_domain, {"nodes": [probe("bad", rate_hz=0.01)], "end": {"duration_s": 5}})
    code, summary = run.finish()
    assert code == 1 and summary["nodes"]["bad"]["exit_code"] == 2
    log = (run.run_dir / "logs" / "bad.log").read_text()
    assert "[FATAL] cannot start" in log and "rate_hz out of range" in log and "Traceback" not in log


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_signal_stops_every_child_and_exits_non_zero(tmp_path: Path, ros_domain: int, sig: int) -> None:
    sc = {"nodes": [probe("a"), probe("b", namespace="n")], "end": {"duration_s": 120}}
    run = Run(tmp_path, ros_domain, sc)
    run.wait_line("graph ready after")
    run.proc.send_signal(sig)
    code, summary = run.finish(timeout_s=30)
    assert code == {signal.SIGINT: 130, signal.SIGTERM: 143}[sig]
    assert summary["reason"] == f"interrupted by {signal.Signals(sig).name}"
    assert all(n["exit_code"] == 0 for n in summary["nodes"].values()), summary["nodes"]  # clean SIGINT exit
    assert "Traceback" not in run.output()
    assert not pids_alive(all_pids(summary))


def test_stubborn_node_is_escalated_to_sigkill(tmp_path: Path, ros_domain: int) -> None:
    sc = {"nodes": [probe("stubborn", ignore_signals=True)], "end": {"duration_s": 1.0}}
    run = Run(tmp_path, ros_domain, sc, "--stop-timeout", "0.5")
    code, summary = run.finish(timeout_s=30)
    assert "escalating to SIGTERM" in run.output() and "escalating to SIGKILL" in run.output()
    assert summary["nodes"]["stubborn"]["exit_code"] == -signal.SIGKILL
    assert code == 1 and summary["ok"] is False  # a required node that will not stop is a failure
    assert not pids_alive(all_pids(summary))


def test_killed_orchestrator_leaves_no_orphans(tmp_path: Path, ros_domain: int) -> None:
    sc = {"nodes": [probe("a"), probe("b")], "end": {"duration_s": 120}}
    run = Run(tmp_path, ros_domain, sc)
    run.wait_line("graph ready after")
    marker = f"PLIANT_RUN_DIR={run.run_dir.resolve()}"

    def children() -> list[int]:
        return processes_with_env(marker)

    assert len(children()) == 2
    os.kill(run.proc.pid, signal.SIGKILL)
    run.proc.wait(timeout=10)
    assert wait_until(lambda: not children(), 15.0), f"orphans: {children()}"


def test_malformed_scenario_starts_nothing(tmp_path: Path, ros_domain: int) -> None:
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump({"nodes": [{"name": "x", "package": "pliant_nodes", "executable": "ghost"}],
                                    "end": {"duration_s": 1}}))
    result = subprocess.run([sys.executable, "-m", "pliant_orchestrator.cli", "run", str(path), "--domain-id",
                             str(ros_domain), "--run-dir", str(tmp_path / "r")], capture_output=True, text=True,
                            cwd=ROOT, check=False)
    assert result.returncode == 2
    assert "no executable 'ghost'" in result.stderr
    assert not (tmp_path / "r").exists()


def test_monitor_teardown_is_bounded_when_dds_hangs(ros_domain: int) -> None:
    import time

    from pliant_core.contract import load_contract
    from pliant_orchestrator.monitor import GraphMonitor

    monitor = GraphMonitor(ros_domain, load_contract())
    release = threading.Event()
    real = monitor.node.destroy_node
    monitor.node.destroy_node = lambda: (release.wait(), real())[1]  # a DDS teardown that hangs
    t0 = time.monotonic()
    assert monitor.close(timeout_s=0.5) is False, "reported, not waited for"
    assert time.monotonic() - t0 < 2.0
    assert not monitor._thread.is_alive(), "the spin thread stopped before the node was destroyed"
    release.set()
    monitor = GraphMonitor(ros_domain, load_contract())
    assert monitor.close() is True


def test_a_run_refuses_a_domain_where_its_nodes_already_run(graph: Graph, tmp_path: Path) -> None:
    """Two runs on one domain used to drive each other silently (readiness, commands and
    results mixed): the second is refused, naming the node — before it starts anything when
    discovery shows the other graph within 1 s, else as soon as both graphs' nodes show (under
    load the orchestrator's discovery of the other graph took longer than 1 s)."""
    from pliant_orchestrator.scenario import NodeSpec
    from pliant_orchestrator.testing import run_cli

    graph.start(NodeSpec(name="probe_a", package="pliant_nodes", executable="pliant_probe", namespace="a"))
    graph.wait_for_nodes(["/a/probe_a"], timeout_s=20)
    code, summary, out = run_cli("run", "sim_smoke", "--domain-id", str(graph.domain_id), "--quiet",
                                 "--set", "probe_a.complete_after_s=25.0", "--run-dir", str(tmp_path / "run"))
    assert code == 2, out[-2000:]
    assert "already runs node(s) of this scenario: /a/probe_a" in summary["reason"]
    assert all(n["exit_code"] is not None or not n["pids"] for n in summary["nodes"].values()), "all stopped"


def test_domain_auto_skips_a_domain_with_nodes(graph: Graph) -> None:
    from pliant_orchestrator.cli import free_domain
    from pliant_orchestrator.scenario import NodeSpec

    graph.start(NodeSpec(name="probe_a", package="pliant_nodes", executable="pliant_probe"))
    graph.wait_for_nodes(["/probe_a"], timeout_s=20)
    other = 1 + (graph.domain_id + 50) % 101
    assert free_domain(candidates=[graph.domain_id, other]) == other
