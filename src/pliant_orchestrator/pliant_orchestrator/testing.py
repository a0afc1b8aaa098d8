"""Graph test harness: unique domain ids, node processes, waiting on topics, clean teardown.

Use from a conftest: ``pytest_plugins = ["pliant_orchestrator.testing"]``; then the
fixtures ``ros_domain`` (a domain id held exclusively by this test, across processes) and
``graph`` (a :class:`Graph` on that domain) are available. Waiting is event-driven with
timeouts; no fixed sleeps.
"""

from __future__ import annotations

import fcntl
import os
import signal
import subprocess
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest

from pliant_orchestrator.launcher import ManagedProcess, child_env, stop_all
from pliant_orchestrator.scenario import NodeSpec

DOMAIN_RANGE = range(1, 102)  # 0 is left to the user's own graph
LOCK_DIR = Path(os.environ.get("PLIANT_DOMAIN_LOCKS", "/tmp/pliant-domain-locks"))


@contextmanager
def exclusive_domain_id() -> Iterator[int]:
    """A ROS domain id that no other process using this harness holds (file locks)."""
    LOCK_DIR.mkdir(parents=True, exist_ok=True)
    ids = list(DOMAIN_RANGE)
    offset = os.getpid() % len(ids)
    for domain in ids[offset:] + ids[:offset]:
        fh = (LOCK_DIR / f"{domain}.lock").open("w")
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            fh.close()
            continue
        try:
            yield domain
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)
            fh.close()
        return
    raise RuntimeError(f"all ROS domain ids {DOMAIN_RANGE.start}-{DOMAIN_RANGE.stop - 1} are in use")


def pids_alive(pids: list[int]) -> list[int]:
    alive = []
    for pid in pids:
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            continue
        # A zombie is not a running process; it only waits to be reaped.
        try:
            state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
        except OSError:
            continue
        if state != "Z":
            alive.append(pid)
    return alive


def processes_with_env(marker: str) -> list[int]:
    """PIDs of processes whose environment contains ``marker`` (catches grandchildren too)."""
    found = []
    needle = marker.encode()
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit() or int(entry.name) == os.getpid():
            continue
        try:
            if needle in (entry / "environ").read_bytes():
                found.append(int(entry.name))
        except OSError:
            continue
    return pids_alive(found)


def wait_until(predicate: Callable[[], bool], timeout_s: float, poll_s: float = 0.05) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(poll_s)
    return predicate()


class Graph:
    """Node processes plus an in-test rclpy listener, all on one domain id."""

    def __init__(self, domain_id: int, log_dir: Path) -> None:
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.node import Node

        os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
        self.domain_id = domain_id
        self.log_dir = log_dir
        self.marker = f"PLIANT_TEST_GRAPH={os.getpid()}-{domain_id}-{id(self)}"
        self.procs: list[ManagedProcess] = []
        self.context = Context()
        rclpy.init(context=self.context, domain_id=domain_id, args=[])
        self.node = Node("pliant_test_listener", context=self.context, enable_rosout=False)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        from rclpy.exceptions import InvalidHandle

        while not self._stop.is_set() and self.context.ok():
            try:
                self.executor.spin_once(timeout_sec=0.05)
            except InvalidHandle:
                # A publisher or subscription the test destroyed (from its own thread) while
                # the executor was building its wait set: rclpy raises here, and the next spin
                # builds one without it. Letting it end this thread stopped every callback of
                # the test's listener for the rest of the test (a loaded suite's live-view test
                # then had none of the graph's values to compare with).
                continue
            except Exception:
                if self._stop.is_set():
                    return
                raise

    def start(self, spec: NodeSpec) -> ManagedProcess:
        key, value = self.marker.split("=", 1)
        env = child_env(self.domain_id, extra={key: value})
        proc = ManagedProcess(spec=spec, log_path=self.log_dir / f"{spec.name}.log", env=env)
        proc.start()
        self.procs.append(proc)
        return proc

    def collect(self, msg_type: Any, topic: str, qos: Any = 10) -> list[Any]:
        """A list that fills with every message received on ``topic`` from now on."""
        received: list[Any] = []
        cond = threading.Condition()

        def cb(msg: Any) -> None:
            with cond:
                received.append(msg)
                cond.notify_all()

        with self.lock:
            self.node.create_subscription(msg_type, topic, cb, qos)
        return received

    def publisher(self, msg_type: Any, topic: str, qos: Any = 10) -> Any:
        with self.lock:
            return self.node.create_publisher(msg_type, topic, qos)

    def wait_for(self, received: list[Any], count: int = 1, timeout_s: float = 15.0) -> list[Any]:
        if not wait_until(lambda: len(received) >= count, timeout_s):
            raise AssertionError(f"expected {count} message(s) within {timeout_s:g} s, got {len(received)}")
        return received

    def wait_for_subscribers(self, pub: Any, count: int = 1, timeout_s: float = 15.0) -> None:
        if not wait_until(lambda: pub.get_subscription_count() >= count, timeout_s):
            raise AssertionError(f"no subscriber matched {pub.topic_name} within {timeout_s:g} s")

    def wait_for_nodes(self, fqns: list[str], timeout_s: float = 15.0) -> None:
        def present() -> bool:
            names = {f"{ns.rstrip('/')}/{n}" for n, ns in self.node.get_node_names_and_namespaces()}
            return all(f in names for f in fqns)

        if not wait_until(present, timeout_s):
            raise AssertionError(f"nodes {fqns} not all in the graph within {timeout_s:g} s")

    def close(self) -> list[int]:
        """Stop every process; returns the PIDs still alive afterwards (should be none)."""
        import rclpy

        stop_all(self.procs, sigint_timeout_s=5.0, sigterm_timeout_s=3.0, log=lambda _m: None)
        self._stop.set()
        self._thread.join(timeout=2.0)
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)
        return processes_with_env(self.marker)


@pytest.fixture
def ros_domain() -> Iterator[int]:
    with exclusive_domain_id() as domain:
        yield domain


@pytest.fixture
def graph(ros_domain: int, tmp_path: Path) -> Iterator[Graph]:
    g = Graph(ros_domain, tmp_path / "logs")
    try:
        yield g
    finally:
        leftover = g.close()
        assert not leftover, f"processes left behind: {leftover}"


def contract_qos(topic_id: str) -> Any:
    """The rclpy QoS profile of a contract topic."""
    from pliant_core.contract import load_contract
    from pliant_nodes.interfaces import qos_profile

    return qos_profile(load_contract().topic(topic_id).qos)


def call_trigger(graph: Graph, name: str, timeout_s: float = 10.0) -> Any:
    """Call a std_srvs/Trigger service and return its response (the test fails on a timeout).
    Like the orchestrator, it sends the request again when no answer comes
    (:func:`pliant_orchestrator.monitor.first_answer`) and calls again while the server refuses
    for not seeing this client yet (:func:`pliant_orchestrator.monitor.call_while_unseen`)."""
    from std_srvs.srv import Trigger

    from pliant_orchestrator.monitor import call_while_unseen, first_answer

    client = graph.node.create_client(Trigger, name)
    assert client.wait_for_service(timeout_sec=timeout_s), f"service {name} not available"
    last: list[Any] = []

    def once() -> tuple[bool, str]:
        result, sent = first_answer(lambda: client.call_async(Trigger.Request()), time.sleep, timeout_s)
        assert result is not None, f"service {name} did not answer ({sent} requests sent)"
        last[:] = [result]
        return bool(last[0].success), str(last[0].message)

    call_while_unseen(once, timeout_s)
    return last[0]


def _ask_for_stacks(proc: subprocess.Popen[str], fired: threading.Event) -> None:
    fired.set()
    proc.send_signal(signal.SIGUSR1)
    time.sleep(3.0)
    proc.kill()


def hung(proc: subprocess.Popen[str], what: str, timeout: float, output: str = "") -> str:
    """What to fail with when ``proc`` (a ``pliant`` command) outlived ``timeout``: it is asked
    for its threads' stacks (SIGUSR1, which the command line registers), then killed; its
    stacks and last output."""
    try:
        proc.send_signal(signal.SIGUSR1)
        out, err = proc.communicate(timeout=3.0)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, err = proc.communicate()
    text = output + (out or "") + (err or "")
    return f"{what} still ran after {timeout:.0f} s; its stacks (on SIGUSR1) and last output:\n{text[-8000:]}"


def run_pliant(args: list[str], timeout: float = 600, cwd: Path | None = None) -> subprocess.CompletedProcess[str]:
    """``python -m pliant_orchestrator.cli`` with ``args``, its output captured; one that outlives
    ``timeout`` fails the test with its stacks (:func:`hung`) instead of a bare timeout."""
    import sys

    from pliant_orchestrator.scenario import project_root

    cmd = [sys.executable, "-m", "pliant_orchestrator.cli", *args]
    proc = subprocess.Popen(cmd, cwd=cwd or project_root(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        out, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        pytest.fail(hung(proc, f"pliant {' '.join(args)}", timeout))
    return subprocess.CompletedProcess(cmd, proc.returncode, out, err)


def run_cli(*args: str, timeout: float = 600) -> tuple[int, dict[str, Any], str]:
    """``pliant`` with ``args`` (which name ``--run-dir``): exit code, summary.json, output."""
    import json

    run_dir = Path(args[args.index("--run-dir") + 1])
    res = run_pliant(list(args), timeout)
    summary = json.loads((run_dir / "summary.json").read_text()) if (run_dir / "summary.json").exists() else {}
    return res.returncode, summary, res.stdout + res.stderr


def node_pids(executable: str, domain: int, namespace: str | None = None) -> list[int]:
    """Processes of a node executable on this ROS domain (by their command line and
    environment), optionally only the one started in ``namespace``."""
    pids = []
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            cmd = (d / "cmdline").read_bytes()
            env = (d / "environ").read_bytes().split(b"\0")
        except OSError:
            continue
        if f"pliant_nodes.{executable}:main".encode() not in cmd or f"ROS_DOMAIN_ID={domain}".encode() not in env:
            continue
        if namespace is not None and f"__ns:=/{namespace.strip('/')}".encode() not in cmd:
            continue
        pids.append(int(d.name))
    return pids_alive(pids)


@dataclass
class Kill:
    """SIGKILL ``executable`` (in ``namespace``) once ``when`` holds for a console line."""

    executable: str
    when: Callable[[str], bool]
    namespace: str | None = None
    node: str | None = None  # the node's name where it is not the executable's
    line: str = ""  # the console line it was killed at

    @property
    def label(self) -> str:
        name = self.node or self.executable
        return f"{self.namespace}.{name}" if self.namespace else name


def run_with_kills(tmp_path: Path, domain: int, scenario_name: str, kills: list[Kill],
                   overrides: tuple[str, ...] = ()) -> tuple[int, dict[str, Any], str]:
    """Run a shipped scenario with every killed node set to respawn (0.2 s), killing them in
    order — each after the previous kill, on the first console line its ``when`` accepts.
    Returns (exit code, summary.json, console output); asserts every kill happened."""
    import json
    import sys

    import yaml

    from pliant_orchestrator.scenario import project_root

    root = project_root()
    scenario = yaml.safe_load((root / "config" / "scenarios" / f"{scenario_name}.yaml").read_text())
    for node in scenario["nodes"]:
        node["params_files"] = [str(root / "config" / f) for f in node.get("params_files", [])]
        if any(k.executable == node["executable"] and k.namespace in (None, node.get("namespace")) for k in kills):
            node.update(respawn=True, respawn_delay_s=0.2)
    path = tmp_path / f"{scenario_name}_kills.yaml"
    path.write_text(yaml.safe_dump(scenario))
    run_dir = tmp_path / "run"
    args = [sys.executable, "-m", "pliant_orchestrator.cli", "run", str(path), "--domain-id", str(domain),
            "--run-dir", str(run_dir)]
    for o in overrides:
        args += ["--set", o]
    proc = subprocess.Popen(args, cwd=root, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    lines: list[str] = []
    todo = list(kills)
    fired = threading.Event()
    overdue = threading.Timer(600.0, _ask_for_stacks, (proc, fired))  # a hung run would block the read below
    overdue.daemon = True
    overdue.start()
    try:
        assert proc.stdout is not None
        for line in proc.stdout:
            lines.append(line)
            if todo and todo[0].when(line):
                k = todo.pop(0)
                pids = node_pids(k.executable, domain, k.namespace)
                assert len(pids) == 1, f"one {k.label} on domain {domain}: {pids}"
                os.kill(pids[0], signal.SIGKILL)
                k.line = line.strip()
        code = proc.wait()
    finally:
        overdue.cancel()
        if proc.poll() is None:
            proc.kill()
    out = "".join(lines)
    if fired.is_set():
        pytest.fail(f"pliant run {scenario_name} still ran after 600 s; its stacks (on SIGUSR1) and last "
                    f"output:\n{out[-8000:]}")
    assert not todo, f"never killed {[k.label for k in todo]}:\n{out[-3000:]}"
    summary = json.loads((run_dir / "summary.json").read_text()) if (run_dir / "summary.json").exists() else {}
    return code, summary, out
