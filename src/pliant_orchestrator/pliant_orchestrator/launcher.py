"""Node processes: start with --ros-args, prefix and log their output, stop them cleanly.

Every child runs in its own session (so a terminal Ctrl-C reaches only the orchestrator,
which then stops the children in order) and gets PR_SET_PDEATHSIG=SIGTERM, so that even a
SIGKILLed orchestrator leaves no orphan behind.
"""

from __future__ import annotations

import ctypes
import json
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

from pliant_orchestrator.scenario import ContainerSpec, NodeSpec, ProcessSpec, executable_command

_PR_SET_PDEATHSIG = 1
_libc: Any = None


def _die_with_parent() -> None:
    global _libc
    try:
        if _libc is None:
            _libc = ctypes.CDLL("libc.so.6", use_errno=True)
        _libc.prctl(_PR_SET_PDEATHSIG, signal.SIGTERM)
    except OSError:  # not Linux: the orchestrator's own shutdown still stops children
        pass


def ros_args(spec: NodeSpec, params_files: list[Path] | None = None) -> list[str]:
    """The ``--ros-args`` part of a node's command line."""
    args = ["--ros-args", "-r", f"__node:={spec.name}"]
    if spec.namespace:
        ns = spec.namespace if spec.namespace.startswith("/") else "/" + spec.namespace
        args += ["-r", f"__ns:={ns.rstrip('/') or '/'}"]
    for f in params_files if params_files is not None else spec.params_files:
        args += ["--params-file", str(f)]
    for key, value in spec.parameters.items():
        # The value is parsed as YAML: JSON-encode it so that strings stay strings ("true",
        # "" and JSON text included) and numbers keep their type.
        args += ["-p", f"{key}:={json.dumps(value)}"]
    for src, dst in spec.remappings.items():
        args += ["-r", f"{src}:={dst}"]
    return args


def container_command(spec: ContainerSpec) -> list[str]:
    """The command line of a container process: ``pliant_container`` with each node's own
    ``--ros-args`` (see :mod:`pliant_nodes.container`)."""
    nodes = [{"label": n.label, "package": n.package, "executable": n.executable, "args": ros_args(n)}
             for n in spec.nodes]
    return [*executable_command("pliant_nodes", "pliant_container"), "--spec", json.dumps(nodes)]


def child_env(domain_id: int, *, extra: dict[str, str] | None = None) -> dict[str, str]:
    """A node process's environment: this one's, the domain, discovery on this host unless
    ``extra`` says otherwise (ROS_AUTOMATIC_DISCOVERY_RANGE, ROS_STATIC_PEERS), unbuffered logs."""
    env = dict(os.environ)
    env["ROS_DOMAIN_ID"] = str(domain_id)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env.pop("ROS_LOCALHOST_ONLY", None)
    env.pop("ROS_STATIC_PEERS", None)
    env["PYTHONUNBUFFERED"] = "1"
    env["RCUTILS_LOGGING_BUFFERED_STREAM"] = "0"
    env.setdefault("RCUTILS_COLORIZED_OUTPUT", "0")
    env.setdefault("RCUTILS_CONSOLE_OUTPUT_FORMAT", "[{severity}] [{time}] [{name}]: {message}")
    if extra:
        env.update(extra)
    return env


def process_cpu_seconds(pid: int) -> float | None:
    """User + system CPU time a live process has used, s (Linux /proc); None when unknown."""
    try:
        with open(f"/proc/{pid}/stat", encoding="ascii") as f:
            fields = f.read().rsplit(")", 1)[1].split()  # after "pid (comm)": state is field 3
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError):
        return None


@dataclass
class ManagedProcess:
    """One node process — or container of nodes — and its bookkeeping (restarts, exit code,
    log file)."""

    spec: ProcessSpec
    log_path: Path
    env: dict[str, str]
    echo: Callable[[str], None] | None = None
    proc: subprocess.Popen[bytes] | None = None
    restarts: int = 0
    exit_codes: list[int] = field(default_factory=list)
    pids: list[int] = field(default_factory=list)
    next_start: float | None = None
    stopping: bool = False
    teardown_watchdog: int = 0  # exits by the node's teardown watchdog (work done, DDS teardown overran)
    _reader: threading.Thread | None = None
    _log: IO[str] | None = None

    @property
    def name(self) -> str:
        return self.spec.label

    def cpu_sample(self) -> tuple[int, float] | None:
        """(pid, CPU seconds so far) of the running process, None when it is not running."""
        if self.proc is None or self.proc.poll() is not None:
            return None
        cpu = process_cpu_seconds(self.proc.pid)
        return None if cpu is None else (self.proc.pid, cpu)

    def command(self) -> list[str]:
        if isinstance(self.spec, ContainerSpec):
            return container_command(self.spec)
        return executable_command(self.spec.package, self.spec.executable) + ros_args(self.spec)

    def start(self) -> None:
        self.log_path.parent.mkdir(parents=True, exist_ok=True)
        if self._log is None:
            self._log = self.log_path.open("a", encoding="utf-8", buffering=1)
        cmd = self.command()
        env = self.env
        crashed = bool(self.exit_codes) and self.exit_codes[-1] < 0
        if crashed and "FASTDDS_BUILTIN_TRANSPORTS" not in env:
            # A process killed by a signal leaves its Fast DDS shared-memory port behind; its
            # successor may open the same port, which the survivors still write to as the dead
            # one's: a respawned needle_ekf once got no message in 580 s (Fast-DDS issues 2811, 5053). The successor
            # talks over UDP loopback only (Fast DDS >= 2.13 reads this variable).
            env = {**env, "FASTDDS_BUILTIN_TRANSPORTS": "UDPv4"}
        self._log.write(f"# start {time.strftime('%H:%M:%S')} (restart {self.restarts}"
                        f"{', UDPv4 only after a crash' if env is not self.env else ''}): {' '.join(cmd)}\n")
        self.proc = subprocess.Popen(
            cmd,
            stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            env=env,
            start_new_session=True,
            preexec_fn=_die_with_parent if sys.platform.startswith("linux") else None,
        )
        self.pids.append(self.proc.pid)
        self.next_start = None
        self._reader = threading.Thread(target=self._pump, args=(self.proc,), daemon=True)
        self._reader.start()

    def _pump(self, proc: subprocess.Popen[bytes]) -> None:
        assert proc.stdout is not None
        prefix = f"[{self.name}] "
        for raw in iter(proc.stdout.readline, b""):
            line = raw.decode("utf-8", "replace").rstrip("\n")
            if self._log is not None:
                try:
                    self._log.write(line + "\n")
                except ValueError:  # log closed during teardown
                    pass
            if self.echo is not None:
                self.echo(prefix + line)
        proc.stdout.close()

    def poll(self) -> int | None:
        """The exit code if the current process has just ended (recorded once), else None."""
        if self.proc is None:
            return None
        code = self.proc.poll()
        if code == -signal.SIGALRM:
            # The node's own teardown watchdog (pliant_nodes.runtime): its work was done and
            # published, only rclpy/DDS teardown overran. Counted, not a failure.
            self.teardown_watchdog += 1
            code = 0
        if code is not None:
            self.exit_codes.append(code)
            self._join_reader()
            self.proc = None
        return code

    @property
    def running(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    @property
    def last_exit_code(self) -> int | None:
        return self.exit_codes[-1] if self.exit_codes else None

    def send(self, sig: int) -> None:
        if self.proc is not None and self.proc.poll() is None:
            try:
                os.killpg(self.proc.pid, sig)
            except ProcessLookupError:
                pass

    def _join_reader(self) -> None:
        if self._reader is not None:
            self._reader.join(timeout=2.0)
            self._reader = None

    def close(self) -> None:
        self._join_reader()
        if self._log is not None:
            self._log.close()
            self._log = None


def stop_all(procs: list[ManagedProcess], *, sigint_timeout_s: float = 5.0,
             sigterm_timeout_s: float = 5.0, log: Callable[[str], None] = print) -> None:
    """SIGINT, then SIGTERM, then SIGKILL, each after its timeout; waits for every child."""
    for p in procs:
        p.stopping = True
    for sig, timeout in ((signal.SIGINT, sigint_timeout_s), (signal.SIGTERM, sigterm_timeout_s),
                         (signal.SIGKILL, 5.0)):
        alive = [p for p in procs if p.running]
        if not alive:
            break
        if sig != signal.SIGINT:
            log(f"escalating to {signal.Signals(sig).name} for: {', '.join(p.name for p in alive)}")
        for p in alive:
            p.send(sig)
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline and any(p.running for p in alive):
            time.sleep(0.02)
    for p in procs:
        if p.proc is not None:
            try:
                p.proc.wait(timeout=5.0)
            except subprocess.TimeoutExpired:
                pass
            p.poll()
        p.close()
