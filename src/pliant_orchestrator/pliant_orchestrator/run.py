"""One orchestrated run: prepare its directory, start, supervise, stop, judge, summarise.

The jobs are cut by module: :mod:`~pliant_orchestrator.rundir` (the run directory),
:mod:`~pliant_orchestrator.launcher` (processes), :mod:`~pliant_orchestrator.supervisor` (the
state machine from start to end), :mod:`~pliant_orchestrator.hosts` (a run spread over hosts),
:mod:`~pliant_orchestrator.summary` (summary.json's entries and the printed summary). This
module holds the sequence.

Once the graph is ready, and again when the run ends, the endpoints the scenario's nodes
opened are checked against the contract (:mod:`pliant_core.graph_audit`); what contradicts it
is printed and listed in summary.json under ``contract.violations`` (the run's outcome does
not depend on it: a lab's driver may add topics of its own)."""

from __future__ import annotations

import faulthandler
import json
import math
import os
import secrets
import signal
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from types import FrameType
from typing import TYPE_CHECKING, Any

from pliant_core.contract import load_contract
from pliant_core.graph_audit import Endpoint, audit
from pliant_orchestrator import rundir
from pliant_orchestrator.errors import DomainBusyError, LaunchError, ScenarioError
from pliant_orchestrator.expectations import judge
from pliant_orchestrator.hosts import discovery_env, external_entry, liveness_topics, members, split_hosts
from pliant_orchestrator.launcher import ManagedProcess, child_env, stop_all
from pliant_orchestrator.scenario import NodeSpec, Scenario, resolved_parameters
from pliant_orchestrator.summary import (
    containers_entries,
    cpu_sample,
    cpu_use,
    final_bag_counts,
    format_summary,
    nodes_entries,
)
from pliant_orchestrator.supervisor import Hosts, Outcome, Supervisor, clashes, refuse_clashes

if TYPE_CHECKING:
    from pliant_orchestrator.monitor import GraphMonitor

EXIT_OK, EXIT_FAILED, EXIT_CONFIG = 0, 1, 2
EXIT_SIGNAL = {signal.SIGINT: 130, signal.SIGTERM: 143}


@dataclass
class RunOptions:
    domain_id: int
    run_dir: Path
    sigint_timeout_s: float = 5.0
    sigterm_timeout_s: float = 5.0
    echo_nodes: bool = True
    progress_interval_s: float = 2.0
    out: Callable[[str], None] | None = None
    domain_check_s: float = 1.0  # look this long for another graph's nodes of the same names before starting
    discovery: str = "localhost"  # localhost | subnet (ROS_AUTOMATIC_DISCOVERY_RANGE)
    peers: tuple[str, ...] = ()  # ROS_STATIC_PEERS
    only: tuple[str, ...] = ()  # start only these nodes here; the others are external (other hosts)
    ends_run: bool = False  # with only: this host judges the end and announces it
    run_id: str = ""  # "" = a new one (a run on one host) or, with only, one all hosts derive alike
    external_grace_s: float = 3.0  # an external node may vanish / fall silent this long before the run fails


MONITOR_CLOSE_HARD_S = 30.0  # s: a monitor teardown still stuck then ends the process (see _Run._close_monitor)


@dataclass
class RunResult:
    ok: bool
    exit_code: int
    reason: str
    summary: dict[str, Any] = field(default_factory=dict)
    clean_teardown: bool = True  # False: a DDS participant may hang the interpreter's exit


class _Console:
    """Serialises the prefixed lines of many readers onto one unbuffered stream."""

    def __init__(self, out: Callable[[str], None] | None) -> None:
        self.lock = threading.Lock()
        self.out = out

    def __call__(self, line: str) -> None:
        with self.lock:
            if self.out is not None:
                self.out(line)
            else:
                sys.stdout.write(line + "\n")
                sys.stdout.flush()


def with_recorder(scenario: Scenario, run_dir: Path, *, storage: str = "mcap") -> Scenario:
    """The scenario plus a recorder (started first) writing every contract topic — or the
    scenario's ``record: {topics: [...], storage: ...}`` — into ``<run dir>/bag``, with the
    scenario, git revision and every node's resolved parameters as custom metadata."""
    import dataclasses

    from pliant_bag.cli import git_revision

    rec = dict(scenario.record)
    params = {spec.label: resolved_parameters(spec) for spec in scenario.nodes}
    custom = {"pliant.scenario": scenario.name, "pliant.git_revision": git_revision(),
              "pliant.parameters": json.dumps(params, default=str)}
    topics = rec.get("topics", [])
    if not isinstance(topics, list) or not all(isinstance(t, str) for t in topics):
        raise ScenarioError(f"scenario {scenario.name!r}: record.topics must be a list of topic names")
    if (run_dir / "bag").exists():
        raise ScenarioError(f"{run_dir / 'bag'} exists already: a bag is never overwritten (choose another run "
                            f"directory)")
    # A requested recording is part of the run: a recorder that fails fails the run.
    # The readiness topics: the run becomes ready (and a paused simulator is resumed) only once
    # the bag holds a message of each (the recorder's metric bag_ready).
    ready = ",".join(name for _, name in scenario.ready_topics(load_contract()))
    spec = NodeSpec(name="recorder", package="pliant_bag", executable="recorder", required=True,
                    parameters={"output": str((run_dir / "bag").resolve()), "storage": str(rec.get("storage", storage)),
                                "topics": ",".join(topics), "custom_data": json.dumps(custom),
                                "ready_topics": ready})
    return dataclasses.replace(scenario, nodes=(spec, *scenario.nodes))


def device_status_topics(scenario: Scenario, contract: Any) -> list[tuple[str, str]]:
    """(topic id, resolved name) of the devices' status topics the scenario's nodes publish
    (simulator, actuator, tracker): their last word goes into summary.json."""
    out = []
    for t in contract.topics.values():
        if t.id.endswith("_status") and t.id != "run_status" and t.type == "diagnostic_msgs/msg/DiagnosticStatus":
            if any(set(n.contract_names) & set(t.publishers) for n in scenario.nodes):
                out += [(t.id, name) for name in scenario.resolve(t.name, t.publishers)]
    return out



def _is_recorder(spec: object) -> bool:
    return isinstance(spec, NodeSpec) and spec.package == "pliant_bag" and spec.executable == "recorder"


def _node_up(monitor: GraphMonitor, proc: ManagedProcess) -> Callable[[], bool]:
    return lambda: set(proc.spec.fqns) <= monitor.node_names() or not proc.running


def _wait(predicate: Callable[[], bool], timeout_s: float) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.05)
    return False


def run_scenario(scenario: Scenario, opts: RunOptions) -> RunResult:
    """Run ``scenario`` to its end; its summary is in ``opts.run_dir/summary.json``."""
    return _Run(scenario, opts).execute()


class _Run:
    """One run's state between its steps: prepare → start → supervise → stop → judge."""

    def __init__(self, scenario: Scenario, opts: RunOptions) -> None:
        self.scenario = scenario
        self.opts = opts
        self.run_dir = opts.run_dir
        self.console = _Console(opts.out)
        # Every node stamps this on its metrics and status: another run's are not counted.
        # A run spread over hosts (--only) shares one id, which each host derives alike.
        self.run_id = opts.run_id or (f"{scenario.name}@domain{opts.domain_id}" if opts.only
                                      else f"{time.strftime('%Y%m%dT%H%M%S')}-{secrets.token_hex(4)}")
        discovery = discovery_env(opts.discovery, opts.peers)
        env = child_env(opts.domain_id, extra={"PLIANT_RUN_DIR": str(self.run_dir.resolve()),
                                               "PLIANT_RUN_ID": self.run_id, **discovery})
        os.environ.update(discovery)  # this process's own participant (the monitor) alike
        if not opts.peers:
            os.environ.pop("ROS_STATIC_PEERS", None)
        self.contract = load_contract()
        local_specs, self.external = split_hosts(scenario, opts.only)
        self.procs = [ManagedProcess(spec=s, log_path=rundir.log_path(self.run_dir, s.label), env=env,
                                     echo=self.console if opts.echo_nodes else None)
                      for s in local_specs]
        self.here = {n.fqn for p in self.procs for n in members(p.spec)}
        self.liveness = liveness_topics(scenario, self.external, self.contract)
        self.externals: dict[str, dict[str, Any]] = {}
        # The recorder and the Foxglove bridge subscribe to every topic by design, the fuzzer publishes on every
        # one: none is audited. Another host's nodes are audited by that host.
        self.audited = {s.fqn: s.contract_names for s in scenario.nodes
                        if s.package != "pliant_bag" and s.executable not in ("fuzzer", "foxglove_bridge")
                        and s.fqn in self.here}
        self.seen: set[Endpoint] = set()
        self.monitor: GraphMonitor | None = None
        self.stop_signal: int | None = None
        self.cpu_start: dict[str, tuple[int, float] | None] = {}
        self.cpu: dict[str, float] = {}
        self.metrics: dict[str, float] = {}
        self.device_status: dict[str, Any] = {}
        self.clean_teardown = True
        self.domain_busy = False
        self.outcome = Outcome(False, "not started", None, 0.0)
        self.started_at = datetime.now(UTC).astimezone()
        self.started = time.monotonic()

    def say(self, text: str) -> None:
        self.console(f"[pliant] {text}")

    def _on_signal(self, signum: int, _frame: FrameType | None) -> None:
        if self.stop_signal is None:
            self.stop_signal = signum

    def execute(self) -> RunResult:
        rundir.prepare(self.run_dir, self.scenario)
        previous = {s: signal.signal(s, self._on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
        try:
            self._start_and_supervise()
        except LaunchError as exc:
            self.outcome = Outcome(False, str(exc), None, 0.0)
            self.domain_busy = isinstance(exc, DomainBusyError)
        except OSError as exc:  # e.g. an executable that cannot be started
            self.outcome = Outcome(False, f"cannot start: {exc}", None, 0.0)
        finally:
            self._stop()
            for s, handler in previous.items():
                signal.signal(s, handler)
        result = self._judge()
        self._close_monitor()  # after the summary: a hung DDS teardown must not cost the results
        result.clean_teardown = self.clean_teardown
        return result

    def _see_externals(self) -> None:
        """What was seen of the other hosts' nodes, once: at the end, or when the run ended early."""
        if self.external and not self.externals:
            self.externals.update({n.label: external_entry(n, self.monitor, self.liveness) for n in self.external})

    def _start_and_supervise(self) -> None:
        from pliant_orchestrator.monitor import GraphMonitor  # rclpy only when a run starts

        scenario, opts, procs = self.scenario, self.opts, self.procs
        monitor = self.monitor = GraphMonitor(
            opts.domain_id, self.contract, scenario.ready_topics(self.contract),
            watch_clock=scenario.end.clock == "sim", run_id=self.run_id,
            liveness=[(tid, name) for tid, name, _ in self.liveness.values()],
            device_status=device_status_topics(scenario, self.contract))
        self.say(f"run {scenario.name} on ROS_DOMAIN_ID={opts.domain_id} → {self.run_dir}")
        if self.external:
            peers = f", peers {', '.join(opts.peers)}" if opts.peers else ""
            ends = "this host ends the run" if opts.ends_run else "the run ends when another host says so"
            self.say(f"this host runs {', '.join(sorted(self.here))}; other hosts run "
                     f"{', '.join(n.fqn for n in self.external)} (run id {self.run_id}; discovery "
                     f"{opts.discovery}{peers}; {ends})")
        # Another graph on this domain would mix its commands, readiness and results with
        # this run's: look for its nodes before starting anything (domain_check_s), and again
        # when the graph is ready — discovery of a running graph took up to ~3 s under load,
        # and by then every node name shows twice.
        _wait(lambda: bool(clashes(monitor, procs)), opts.domain_check_s)
        refuse_clashes(monitor, procs, opts.domain_id)
        for p in procs:
            p.start()
            if _is_recorder(p.spec):
                # The recorder subscribes to the contract's topics when it starts: wait for it,
                # so that the bag holds the run from its first message.
                if not _wait(_node_up(monitor, p), 30.0):
                    raise LaunchError("the recorder did not come up within 30 s (see logs/recorder.log)")
        hosts = Hosts(external=[n.fqn for n in self.external], liveness=self.liveness,
                      follower=bool(opts.only) and not opts.ends_run, grace_s=opts.external_grace_s)
        supervisor = Supervisor(scenario, procs, monitor, say=self.say, t_start=time.monotonic(),
                                ready_topics=scenario.ready_topics(self.contract), domain_id=opts.domain_id,
                                ready_metrics=("bag_ready",) if any(_is_recorder(p.spec) for p in procs) else (),
                                progress_interval_s=opts.progress_interval_s, on_ready=self._on_ready,
                                hosts=hosts, stopped=lambda: self.stop_signal)
        self.outcome = supervisor.run()
        if self.external:
            self._see_externals()  # before saying it ended: the other hosts' nodes then stop
            monitor.publish_run_state(self.outcome.ok, f"ended: {self.outcome.reason}")
        if self.outcome.ready_after_s is not None:
            self.seen.update(monitor.endpoints(self.audited))  # endpoints opened later (by a task, on a message)

    def _on_ready(self) -> None:
        monitor = self.monitor
        assert monitor is not None
        refuse_clashes(monitor, self.procs, self.opts.domain_id)
        self.cpu_start = cpu_sample(self.procs)
        self.seen.update(monitor.endpoints(self.audited))
        monitor.publish_run_state(True, "started")
        for service_id, name in self.scenario.ready_calls(self.contract):
            servers = set(self.contract.services[service_id].servers)
            if self.external and not any(servers & set(n.contract_names)
                                         for n in self.scenario.nodes if n.fqn in self.here):
                self.say(f"ready.call {service_id}: left to the host that runs its server")
                continue
            called, message = monitor.call_trigger(name)
            if not called:
                raise LaunchError(f"ready.call {service_id}: {name} failed: {message}")
            self.say(f"called {name}: {message}")

    def _stop(self) -> None:
        """Stop every process and read the last of the graph (always, however the run ended)."""
        self.cpu = cpu_use(self.procs, self.cpu_start)
        self._see_externals()  # (the run ended early): before the monitor closes
        self.say("stopping nodes")
        stop_all(self.procs, sigint_timeout_s=self.opts.sigint_timeout_s,
                 sigterm_timeout_s=self.opts.sigterm_timeout_s, log=self.say)
        monitor = self.monitor
        self.metrics = monitor.flat_metrics() if monitor is not None else {}
        self.device_status = dict(monitor.device_status) if monitor is not None else {}
        self.metrics.update(final_bag_counts(self.procs))

    def _close_monitor(self) -> None:
        """Close the orchestrator's DDS participant, bounded twice.

        ``GraphMonitor.close`` gives up after 10 s, but only if this thread gets the GIL
        back: a Fast DDS deadlock inside an rclpy call that holds it (the participant's
        teardown just after every node's exit) would outlast that bound. So faulthandler's
        own C thread, which needs no GIL, bounds it as well: past ``MONITOR_CLOSE_HARD_S`` it
        writes every thread's stack to stderr and ends the process (exit 1). The summary is
        written before either can happen."""
        monitor = self.monitor
        if monitor is None:
            return
        try:  # the process's own stderr: a caller may have replaced sys.stderr by one without a descriptor
            faulthandler.dump_traceback_later(MONITOR_CLOSE_HARD_S, exit=True, file=sys.__stderr__ or sys.stderr)
            armed = True
        except (OSError, ValueError, RuntimeError, AttributeError):  # no stderr at all: the 10 s bound alone
            armed = False
        try:
            if not monitor.close(timeout_s=10.0):
                self.clean_teardown = False
                self.say("the orchestrator's DDS participant did not close within 10 s: left to the process exit")
        finally:
            if armed:
                faulthandler.cancel_dump_traceback_later()

    def _judge(self) -> RunResult:
        """Figures, the contract audit, the exit codes and the expectations; summary.json."""
        scenario, run_dir, say = self.scenario, self.run_dir, self.say
        if scenario.report:
            try:
                from pliant_orchestrator.reports import make_report

                figures = make_report(scenario.report, run_dir)
                say(f"figures: {', '.join(f.name for f in figures) or 'none (no data was written)'}")
            except Exception as exc:  # a figure must never lose the run's summary
                say(f"figures could not be made: {exc}")
        violations = audit(self.contract, self.seen)
        for v in violations:
            say(f"contract: {v}")
        ok, reason = self.outcome.ok, self.outcome.reason
        failed_exit = [p.name for p in self.procs if p.spec.required and p.last_exit_code not in (0, None)]
        if ok and failed_exit:
            ok = False
            reason += f"; required node(s) ended with a non-zero exit code: {', '.join(failed_exit)}"
        foreign = dict(self.monitor.foreign) if self.monitor is not None else {}
        if foreign:
            say(f"ignored metrics/status of another run on this domain: "
                f"{', '.join(f'{k} ({n} messages)' for k, n in sorted(foreign.items()))}")
        final_metrics = {k: v for k, v in sorted(self.metrics.items()) if math.isfinite(v)}
        expectations, unmet = judge(scenario.expect, final_metrics)
        if ok and unmet:
            ok = False
            reason += f"; {unmet}"
        if self.stop_signal is not None:
            exit_code = EXIT_SIGNAL.get(signal.Signals(self.stop_signal), EXIT_FAILED)
        elif self.domain_busy:
            exit_code = EXIT_CONFIG
        else:
            exit_code = EXIT_OK if ok else EXIT_FAILED
        opts, out = self.opts, self.outcome
        summary = {
            "scenario": scenario.name,
            "run_id": self.run_id,
            "ok": ok,
            "reason": reason,
            "exit_code": exit_code,
            "domain_id": opts.domain_id,
            "discovery": {"range": opts.discovery, "peers": list(opts.peers)},
            "started_at": self.started_at.isoformat(timespec="seconds"),
            "wall_time_s": round(time.monotonic() - self.started, 3),
            "ready_after_s": None if out.ready_after_s is None else round(out.ready_after_s, 3),
            "run_time_s": round(out.run_time_s, 3),
            "nodes": nodes_entries(self.procs, run_dir, self.cpu, self.externals),
            "containers": containers_entries(self.procs, run_dir, self.cpu),
            "orchestrator_cpu_core_fraction": self.cpu.get("(orchestrator)"),
            "metrics": final_metrics,
            # The devices' last word (an actuator that stopped on its command timeout says "timeout").
            "device_status": self.device_status,
            "metrics_not_reached": sorted(k for k, v in self.metrics.items() if not math.isfinite(v)),
            "expectations": expectations,
            "contract": {"endpoints_checked": len(self.seen), "violations": violations},
            "foreign_run_messages": foreign,
            "artefacts": rundir.artefacts(run_dir),
        }
        rundir.write_summary(run_dir, summary)
        for line in format_summary(summary, run_dir).splitlines():
            say(line)
        return RunResult(ok=ok, exit_code=exit_code, reason=reason, summary=summary)  # teardown: execute()
