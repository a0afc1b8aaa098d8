"""A container process creates each node from its own arguments, ends when all of them have
asked to, and refuses a malformed spec or a bad node configuration with exit 2 naming it."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from pliant_nodes.container import ContainerSpecError, component_class, parse_spec
from pliant_nodes.finger_controller import FingerControllerNode
from pliant_nodes.probe import Probe
from pliant_nodes.target_finger_controller import TargetFingerController

ROOT = Path(__file__).resolve().parents[2]


def _container(spec: object, domain: int, timeout_s: float = 60.0) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "ROS_DOMAIN_ID": str(domain), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
           "RCUTILS_CONSOLE_OUTPUT_FORMAT": "[{severity}] [{name}]: {message}"}
    text = spec if isinstance(spec, str) else json.dumps(spec)
    return subprocess.run([sys.executable, "-u", "-m", "pliant_orchestrator.entry", "pliant_nodes.container:main",
                           "--spec", text], capture_output=True, text=True, timeout=timeout_s, env=env, cwd=ROOT)


def _probe(label: str, name: str, ns: str, **params: object) -> dict[str, object]:
    args = ["--ros-args", "-r", f"__node:={name}", "-r", f"__ns:={ns}"]
    for k, v in params.items():
        args += ["-p", f"{k}:={json.dumps(v)}"]
    return {"label": label, "package": "pliant_nodes", "executable": "pliant_probe", "args": args}


def test_components_are_the_node_classes() -> None:
    assert component_class("pliant_nodes", "pliant_probe") is Probe
    assert component_class("pliant_nodes", "finger_controller") is FingerControllerNode
    assert FingerControllerNode.executor_kind == "events" and Probe.executor_kind == "single"
    assert component_class("pliant_nodes", "target_finger_controller") is TargetFingerController
    assert TargetFingerController.executor_kind == "events"
    with pytest.raises(ContainerSpecError, match=r"no node pliant_nodes/nope .*: .*pliant_nodes/pliant_probe"):
        component_class("pliant_nodes", "nope")
    with pytest.raises(ContainerSpecError, match="not valid JSON"):
        parse_spec("[")
    with pytest.raises(ContainerSpecError, match=r"--spec\[0\]: needs string fields"):
        parse_spec('[{"label": 1}]')


def test_nodes_keep_their_own_names_and_parameters_and_the_process_ends_with_them(ros_domain: int) -> None:
    done = _container([_probe("a.p", "p", "/a", rate_hz=20.0, exit_after_s=0.3),
                       _probe("q", "q", "/", rate_hz=5.0, exit_after_s=1.0, exit_code=3)], ros_domain)
    out = done.stdout + done.stderr
    assert done.returncode == 3, out  # the first non-zero code a node asked for
    assert "container: 2 nodes (a.p, q) on the single executor" in out
    assert "[INFO] [a.p]: probe up, heartbeat at 20 Hz" in out
    assert "[INFO] [q]: probe up, heartbeat at 5 Hz" in out
    assert "[INFO] [a.p]: finished (code 0); 1 of 2 nodes of this process still running" in out
    assert "Traceback" not in out


def test_a_bad_node_configuration_names_the_node(ros_domain: int) -> None:
    done = _container([_probe("good", "good", "/"), _probe("ns.bad", "bad", "/ns", rate_hz=-5.0)], ros_domain)
    assert done.returncode == 2
    assert "[FATAL] cannot start ns.bad:" in done.stderr and "rate_hz" in done.stderr
    assert "Traceback" not in done.stdout + done.stderr
    bad = _container("{}", ros_domain)
    assert bad.returncode == 2 and "--spec must be a non-empty JSON list" in bad.stderr


HANGING_TEARDOWN = """
import sys, time
import rclpy.node
rclpy.node.Node.destroy_node = lambda self: time.sleep(60)  # rclpy/DDS teardown that never returns
from pliant_nodes.probe import main
sys.exit(main(["probe", "--ros-args", "-p", "rate_hz:=20.0", "-p", "exit_after_s:=0.3"]))
"""


def test_a_teardown_that_hangs_in_rclpy_is_ended_by_its_watchdog(ros_domain: int) -> None:
    from pliant_nodes.runtime import TEARDOWN_WATCHDOG_S

    env = {**os.environ, "ROS_DOMAIN_ID": str(ros_domain), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    done = subprocess.run([sys.executable, "-u", "-c", HANGING_TEARDOWN], capture_output=True, text=True,
                          timeout=60, env=env, cwd=ROOT)
    assert done.returncode == -14, done.stdout + done.stderr  # SIGALRM at its default action
    assert "Timeout (0:00:03)!" in done.stderr, "the stacks were dumped first, as evidence"
    assert TEARDOWN_WATCHDOG_S <= 5, "before the orchestrator's SIGTERM (5 s after its SIGINT)"


def test_the_orchestrator_counts_a_watchdog_exit_as_clean(tmp_path: Path) -> None:
    from pliant_orchestrator.launcher import ManagedProcess
    from pliant_orchestrator.scenario import NodeSpec

    p = ManagedProcess(spec=NodeSpec(name="x", package="pliant_nodes", executable="pliant_probe"),
                       log_path=tmp_path / "x.log", env=dict(os.environ))
    p.proc = subprocess.Popen([sys.executable, "-c", "import os, signal; os.kill(os.getpid(), signal.SIGALRM)"])
    p.proc.wait(timeout=30)
    assert p.poll() == 0 and p.last_exit_code == 0 and p.teardown_watchdog == 1


REANNOUNCING = """
import sys, time
from pliant_nodes import runtime
original, t0 = runtime.reannounce_entities, time.monotonic()


def counted(node):
    before = len(list(node.publishers))
    original(node)
    print(f"reannounced at {time.monotonic() - t0:.2f} s, publishers {before} -> {len(list(node.publishers))}",
          flush=True)


runtime.reannounce_entities = counted
from pliant_nodes.probe import main
sys.exit(main(["probe", "--ros-args", "-p", "rate_hz:=20.0", "-p", "exit_after_s:=5.0"]))
"""


def test_a_node_process_announces_its_entities_again_after_it_starts(ros_domain: int) -> None:
    """Discovery names endpoints from the process's announcements; one lost under load held a
    respawned controller's commands unnamed (refused) for 7 s: each process announces again at
    REANNOUNCE_AFTER_S of its spin, and the hidden publisher that does it does not stay."""
    from pliant_nodes.runtime import REANNOUNCE_AFTER_S

    env = {**os.environ, "ROS_DOMAIN_ID": str(ros_domain), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    done = subprocess.run([sys.executable, "-u", "-c", REANNOUNCING], capture_output=True, text=True,
                          timeout=60, env=env, cwd=ROOT)
    out = done.stdout + done.stderr
    assert done.returncode == 0, out
    lines = [ln.split() for ln in done.stdout.splitlines() if ln.startswith("reannounced at")]
    assert len(lines) == len(REANNOUNCE_AFTER_S) == 3, out
    at = [float(ln[2]) for ln in lines]
    assert at == sorted(at) and at[-1] - at[0] >= REANNOUNCE_AFTER_S[-1] - REANNOUNCE_AFTER_S[0] - 0.2, at
    assert all(ln[5] == ln[7] for ln in lines), "the announcing publisher stayed"
