"""One orchestrated run: resolve, start, wait for readiness, supervise, stop, summarise.

Once the graph is ready, and again when the run ends, the endpoints the scenario's nodes
opened are checked against the contract (:mod:`pliant_core.graph_audit`); what contradicts it
is printed and listed in summary.json under ``contract.violations`` (the run's outcome does
not depend on it: a lab's driver may add topics of its own)."""

from __future__ import annotations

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
from typing import Any

import yaml

from pliant_core.contract import load_contract
from pliant_core.graph_audit import Endpoint, audit
from pliant_orchestrator.errors import DomainBusyError, LaunchError, ScenarioError
from pliant_orchestrator.expectations import format_results, judge
from pliant_orchestrator.launcher import ManagedProcess, child_env, stop_all
from pliant_orchestrator.scenario import ContainerSpec, NodeSpec, ProcessSpec, Scenario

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


@dataclass
class RunResult:
    ok: bool
    exit_code: int
    reason: str
    summary: dict[str, Any] = field(default_factory=dict)
    clean_teardown: bool = True  # False: a DDS participant may hang the interpreter's exit


def default_run_dir(scenario: Scenario, base: Path | None = None) -> Path:
    stamp = time.strftime("%Y%m%d-%H%M%S")
    return (base or Path.cwd() / "runs") / f"{stamp}-{scenario.name}"


def _matches(key: str, spec: NodeSpec) -> bool:
    return key in ("/**", spec.name, "/" + spec.name, spec.fqn, spec.fqn.lstrip("/"))


def resolved_parameters(spec: NodeSpec) -> dict[str, Any]:
    """Parameters as the node will see them: its files in order, then the overrides."""
    merged: dict[str, Any] = {}
    for f in spec.params_files:
        data = yaml.safe_load(f.read_text(encoding="utf-8")) or {}
        for key, block in data.items():
            if isinstance(block, dict) and _matches(str(key), spec):
                merged.update(block.get("ros__parameters") or {})
    merged.update(spec.parameters)
    return merged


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

    from pliant_orchestrator.bagcli import git_revision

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
    spec = NodeSpec(name="recorder", package="pliant_bag", executable="recorder", required=True,
                    parameters={"output": str((run_dir / "bag").resolve()), "storage": str(rec.get("storage", storage)),
                                "topics": ",".join(topics), "custom_data": json.dumps(custom)})
    return dataclasses.replace(scenario, nodes=(spec, *scenario.nodes))


def _final_bag_counts(procs: list[ManagedProcess]) -> dict[str, float]:
    """The recorder's own final counts, from the closed bag (its last metrics message may
    not reach the orchestrator before the recorder exits)."""
    for p in procs:
        spec = p.spec
        if not (isinstance(spec, NodeSpec) and spec.package == "pliant_bag" and spec.executable == "recorder"):
            continue
        meta_path = Path(str(spec.parameters.get("output", ""))) / "metadata.yaml"
        try:
            meta = yaml.safe_load(meta_path.read_text(encoding="utf-8"))["rosbag2_bagfile_information"]
            counts = json.loads((meta.get("custom_data") or {}).get("pliant.counts", "{}"))
        except (OSError, KeyError, TypeError, ValueError, yaml.YAMLError):
            return {}
        if counts:
            return {"bag_messages": float(sum(c["recorded"] for c in counts.values())),
                    "bag_messages_lost": float(sum(c["lost"] for c in counts.values()))}
        return {"bag_messages": float(meta.get("message_count", 0))}
    return {}


def _clashes(monitor: Any, procs: list[ManagedProcess]) -> list[str]:
    """This run's node names that discovery sees more often than this run started them (every
    incarnation counts: a respawned node's killed predecessor stays in the graph until its
    lease ends)."""
    counts = monitor.node_name_counts()
    mine: dict[str, int] = {}
    for p in procs:
        for fqn in p.spec.fqns:
            mine[fqn] = mine.get(fqn, 0) + len(p.pids)
    return sorted(fqn for p in procs for fqn in p.spec.fqns if counts.get(fqn, 0) > mine.get(fqn, 0))


def _refuse_clashes(monitor: Any, procs: list[ManagedProcess], domain_id: int) -> None:
    if clash := _clashes(monitor, procs):
        raise DomainBusyError(f"ROS_DOMAIN_ID={domain_id} already runs node(s) of this scenario: "
                              f"{', '.join(clash)} (another run?): choose another --domain-id")


def _node_up(monitor: Any, proc: ManagedProcess) -> Callable[[], bool]:
    return lambda: set(proc.spec.fqns) <= monitor.node_names() or not proc.running


def _wait(predicate: Callable[[], bool], timeout_s: float) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.05)
    return False


def split_hosts(scenario: Scenario, only: tuple[str, ...]) -> tuple[list[ProcessSpec], list[NodeSpec]]:
    """(the processes to start here, the nodes another host runs) for ``--only``: a process is
    started here when it hosts a node named in ``only`` (by name, label or full name)."""
    procs = list(scenario.processes())
    if not only:
        return procs, []
    known = {k for n in scenario.nodes for k in (n.name, n.label, n.fqn)}
    unknown = sorted(set(only) - known)
    if unknown:
        raise ScenarioError(f"--only names node(s) the scenario {scenario.name!r} lacks: {', '.join(unknown)}; "
                            f"its nodes: {', '.join(n.label for n in scenario.nodes)}")
    wanted = set(only)
    hosts = [p for p in procs if any({n.name, n.label, n.fqn} & wanted for n in _members(p))]
    here = {n.fqn for p in hosts for n in _members(p)}
    return hosts, [n for n in scenario.nodes if n.fqn not in here]


def _members(p: ProcessSpec) -> tuple[NodeSpec, ...]:
    return p.nodes if isinstance(p, ContainerSpec) else (p,)


def liveness_topics(scenario: Scenario, external: list[NodeSpec], contract: Any) -> dict[str, tuple[str, str, float]]:
    """For each external node, the periodic contract topic it publishes at the highest rate
    ({node fqn: (topic id, resolved name, rate Hz)}): silence there past its timeout means
    the node (or its host) is gone, long before DDS drops it from the graph (a killed
    process stays there until its lease ends, 20 s with Fast DDS's defaults)."""
    out: dict[str, tuple[str, str, float]] = {}
    for n in external:
        best: tuple[str, str, float] | None = None
        for t in contract.topics.values():
            if t.rate_hz <= 0 or not set(n.contract_names) & set(t.publishers):
                continue
            name = t.name if t.name.startswith("/") else f"{n.namespace.rstrip('/')}/{t.name}".replace("//", "/")
            name = name if name.startswith("/") else "/" + name
            if best is None or t.rate_hz > best[2]:
                best = (t.id, name, float(t.rate_hz))
        if best is not None:
            out[n.fqn] = best
    return out


def device_status_topics(scenario: Scenario, contract: Any) -> list[tuple[str, str]]:
    """(topic id, resolved name) of the devices' status topics the scenario's nodes publish
    (simulator, actuator, tracker): their last word goes into summary.json."""
    out = []
    for t in contract.topics.values():
        if t.id.endswith("_status") and t.id != "run_status" and t.type == "diagnostic_msgs/msg/DiagnosticStatus":
            if any(set(n.contract_names) & set(t.publishers) for n in scenario.nodes):
                out += [(t.id, name) for name in scenario.resolve(t.name, t.publishers)]
    return out


def silence_timeout(rate_hz: float) -> float:
    """How long a periodic topic may be silent before its publisher counts as gone, s."""
    return max(1.0, 10.0 / rate_hz)


def run_scenario(scenario: Scenario, opts: RunOptions) -> RunResult:
    from pliant_orchestrator.monitor import GraphMonitor  # rclpy only when a run starts

    console = _Console(opts.out)
    say = lambda text: console(f"[pliant] {text}")
    run_dir = opts.run_dir
    (run_dir / "logs").mkdir(parents=True, exist_ok=True)
    (run_dir / "params").mkdir(exist_ok=True)
    (run_dir / "scenario.yaml").write_text(yaml.safe_dump(scenario.to_dict(), sort_keys=False), encoding="utf-8")
    for spec in scenario.nodes:
        (run_dir / "params" / f"{spec.label}.yaml").write_text(
            yaml.safe_dump({spec.fqn: {"ros__parameters": resolved_parameters(spec)}}, sort_keys=False),
            encoding="utf-8",
        )

    stop_signal: list[int] = []

    def on_signal(signum: int, _frame: FrameType | None) -> None:
        if not stop_signal:
            stop_signal.append(signum)

    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    # Every node stamps this on its metrics and status: another run's are not counted.
    # A run spread over hosts (--only) shares one id, which each host derives alike.
    run_id = opts.run_id or (f"{scenario.name}@domain{opts.domain_id}" if opts.only
                             else f"{time.strftime('%Y%m%dT%H%M%S')}-{secrets.token_hex(4)}")
    discovery = discovery_env(opts.discovery, opts.peers)
    env = child_env(opts.domain_id, extra={"PLIANT_RUN_DIR": str(run_dir.resolve()), "PLIANT_RUN_ID": run_id,
                                           **discovery})
    os.environ.update(discovery)  # this process's own participant (the monitor) alike
    if not opts.peers:
        os.environ.pop("ROS_STATIC_PEERS", None)
    contract = load_contract()
    local_specs, external = split_hosts(scenario, opts.only)
    procs = [
        ManagedProcess(spec=s, log_path=run_dir / "logs" / f"{s.label}.log", env=env,
                       echo=console if opts.echo_nodes else None)
        for s in local_specs
    ]
    here = {n.fqn for p in procs for n in _members(p.spec)}
    liveness = liveness_topics(scenario, external, contract)
    externals: dict[str, dict[str, Any]] = {}

    def see_externals() -> None:
        """What was seen of the other hosts' nodes, once: at the end, or when the run ended early."""
        if external and not externals:
            externals.update({n.label: _external_entry(n, monitor, liveness) for n in external})
    monitor = None
    # The recorder and the Foxglove bridge subscribe to every topic by design, the fuzzer publishes on every one:
    # none is audited. Another host's nodes are audited by that host.
    audited = {s.fqn: s.contract_names for s in scenario.nodes
               if s.package != "pliant_bag" and s.executable not in ("fuzzer", "foxglove_bridge") and s.fqn in here}
    seen: set[Endpoint] = set()
    cpu_start: dict[str, tuple[int, float] | None] = {}
    clean_teardown = True
    domain_busy = False
    reason = "not started"
    ok = False
    started_at = datetime.now(UTC).astimezone()
    started = time.monotonic()
    ready_after: float | None = None
    elapsed = 0.0
    try:
        monitor = GraphMonitor(opts.domain_id, contract, scenario.ready_topics(contract),
                               watch_clock=scenario.end.clock == "sim", run_id=run_id,
                               liveness=[(tid, name) for tid, name, _ in liveness.values()],
                               device_status=device_status_topics(scenario, contract))
        say(f"run {scenario.name} on ROS_DOMAIN_ID={opts.domain_id} → {run_dir}")
        if external:
            peers = f", peers {', '.join(opts.peers)}" if opts.peers else ""
            ends = "this host ends the run" if opts.ends_run else "the run ends when another host says so"
            say(f"this host runs {', '.join(sorted(here))}; other hosts run {', '.join(n.fqn for n in external)} "
                f"(run id {run_id}; discovery {opts.discovery}{peers}; {ends})")
        # Another graph on this domain would mix its commands, readiness and results with
        # this run's: look for its nodes before starting anything (domain_check_s), and again
        # when the graph is ready — discovery of a running graph took up to ~3 s under load,
        # and by then every node name shows twice.
        _wait(lambda: bool(_clashes(monitor, procs)), opts.domain_check_s)
        _refuse_clashes(monitor, procs, opts.domain_id)
        for p in procs:
            p.start()
            if isinstance(p.spec, NodeSpec) and p.spec.package == "pliant_bag" and p.spec.executable == "recorder":
                # The recorder subscribes to the contract's topics when it starts: wait for it,
                # so that the bag holds the run from its first message.
                if not _wait(_node_up(monitor, p), 30.0):
                    raise LaunchError("the recorder did not come up within 30 s (see logs/recorder.log)")
        t_start = time.monotonic()

        def on_ready() -> None:
            _refuse_clashes(monitor, procs, opts.domain_id)
            cpu_start.update({p.name: p.cpu_sample() for p in procs})
            cpu_start["(wall)"] = (0, time.monotonic())
            cpu_start["(orchestrator)"] = (0, time.process_time())
            seen.update(monitor.endpoints(audited))
            monitor.publish_run_state(True, "started")
            for service_id, name in scenario.ready_calls(contract):
                servers = set(contract.services[service_id].servers)
                if external and not any(servers & set(n.contract_names) for n in scenario.nodes if n.fqn in here):
                    say(f"ready.call {service_id}: left to the host that runs its server")
                    continue
                called, message = monitor.call_trigger(name)
                if not called:
                    raise LaunchError(f"ready.call {service_id}: {name} failed: {message}")
                say(f"called {name}: {message}")

        hosts = Hosts(external=[n.fqn for n in external], liveness=liveness,
                      follower=bool(opts.only) and not opts.ends_run, grace_s=opts.external_grace_s)
        ok, reason, ready_after, elapsed = _supervise(scenario, procs, monitor, opts, say, stop_signal, t_start,
                                                      on_ready=on_ready, hosts=hosts)
        if external:
            see_externals()  # before saying it ended: the other hosts' nodes then stop
            monitor.publish_run_state(ok, f"ended: {reason}")
        if ready_after is not None:
            seen.update(monitor.endpoints(audited))  # endpoints opened later (by a task, on a message)
    except LaunchError as exc:
        reason = str(exc)
        ok = False
        domain_busy = isinstance(exc, DomainBusyError)
    except OSError as exc:  # e.g. an executable that cannot be started
        reason = f"cannot start: {exc}"
        ok = False
    finally:
        cpu = _cpu_use(procs, cpu_start)
        see_externals()  # (the run ended early): before the monitor closes
        say("stopping nodes")
        stop_all(procs, sigint_timeout_s=opts.sigint_timeout_s, sigterm_timeout_s=opts.sigterm_timeout_s, log=say)
        metrics = monitor.flat_metrics() if monitor is not None else {}
        device_status = dict(monitor.device_status) if monitor is not None else {}
        metrics.update(_final_bag_counts(procs))
        if monitor is not None and not monitor.close():
            clean_teardown = False
            say("the orchestrator's DDS participant did not close within 10 s: left to the process exit")
        for s, handler in previous.items():
            signal.signal(s, handler)

    if scenario.report:
        try:
            from pliant_orchestrator.reports import make_report

            figures = make_report(scenario.report, run_dir)
            say(f"figures: {', '.join(f.name for f in figures) or 'none (no data was written)'}")
        except Exception as exc:  # a figure must never lose the run's summary
            say(f"figures could not be made: {exc}")
    violations = audit(contract, seen)
    for v in violations:
        say(f"contract: {v}")
    failed_exit = [p.name for p in procs if p.spec.required and p.last_exit_code not in (0, None)]
    if ok and failed_exit:
        ok = False
        reason += f"; required node(s) ended with a non-zero exit code: {', '.join(failed_exit)}"
    foreign = dict(monitor.foreign) if monitor is not None else {}
    if foreign:
        say(f"ignored metrics/status of another run on this domain: "
            f"{', '.join(f'{k} ({n} messages)' for k, n in sorted(foreign.items()))}")
    final_metrics = {k: v for k, v in sorted(metrics.items()) if math.isfinite(v)}
    expectations, unmet = judge(scenario.expect, final_metrics)
    if ok and unmet:
        ok = False
        reason += f"; {unmet}"
    if stop_signal:
        exit_code = EXIT_SIGNAL.get(signal.Signals(stop_signal[0]), EXIT_FAILED)
    elif domain_busy:
        exit_code = EXIT_CONFIG
    else:
        exit_code = EXIT_OK if ok else EXIT_FAILED
    summary = {
        "scenario": scenario.name,
        "run_id": run_id,
        "ok": ok,
        "reason": reason,
        "exit_code": exit_code,
        "domain_id": opts.domain_id,
        "discovery": {"range": opts.discovery, "peers": list(opts.peers)},
        "started_at": started_at.isoformat(timespec="seconds"),
        "wall_time_s": round(time.monotonic() - started, 3),
        "ready_after_s": None if ready_after is None else round(ready_after, 3),
        "run_time_s": round(elapsed, 3),
        # One entry per node; the nodes of a container share its process (its pids, exit
        # codes, CPU and log), listed once more under "containers".
        "nodes": {**{label: {**_process_entry(p, run_dir, cpu),
                             "container": p.name if isinstance(p.spec, ContainerSpec) else None}
                     for p in procs for label in _labels(p)},
                  **externals},
        "containers": {p.name: {**_process_entry(p, run_dir, cpu), "nodes": _labels(p)}
                       for p in procs if isinstance(p.spec, ContainerSpec)},
        "orchestrator_cpu_core_fraction": cpu.get("(orchestrator)"),
        "metrics": final_metrics,
        # The devices' last word (an actuator that stopped on its command timeout says "timeout").
        "device_status": device_status,
        "metrics_not_reached": sorted(k for k, v in metrics.items() if not math.isfinite(v)),
        "expectations": expectations,
        "contract": {"endpoints_checked": len(seen), "violations": violations},
        "foreign_run_messages": foreign,
        "artefacts": sorted(
            str(f.relative_to(run_dir)) for f in run_dir.rglob("*")
            if f.is_file() and f.parts[len(run_dir.parts)] not in ("logs", "params", "checkpoints")
            and f.name not in ("summary.json", "scenario.yaml")
        ),
    }
    (run_dir / "summary.json").write_text(json.dumps(summary, indent=2) + "\n", encoding="utf-8")
    for line in format_summary(summary, run_dir).splitlines():
        say(line)
    return RunResult(ok=ok, exit_code=exit_code, reason=reason, summary=summary, clean_teardown=clean_teardown)


@dataclass
class Hosts:
    """The other hosts' part of a run spread over several (``--only``)."""

    external: list[str] = field(default_factory=list)  # fully qualified names
    liveness: dict[str, tuple[str, str, float]] = field(default_factory=dict)  # fqn → (topic id, name, rate)
    follower: bool = False  # the run ends when another host's orchestrator says it ended
    grace_s: float = 3.0
    missing_since: dict[str, float] = field(default_factory=dict)
    graph_every_s: float = 0.5  # the node list is asked for at most this often (a graph query each)
    _present: tuple[float, set[str]] | None = None

    def lost(self, monitor: Any, now: float) -> str | None:
        """Why the run must end: an external node gone from the graph, or silent on its
        periodic topic, for longer than the grace (None while all are there)."""
        if self._present is None or now - self._present[0] >= self.graph_every_s:
            self._present = (now, set(monitor.node_names()))
        present = self._present[1]
        why = []
        for fqn in self.external:
            gone = fqn not in present
            live = self.liveness.get(fqn)
            quiet = None
            if live is not None:
                last = monitor.last_seen.get(live[1])
                timeout = silence_timeout(live[2])
                if last is not None and now - last > timeout:
                    quiet = f"no message on {live[1]} for {now - last:.1f} s (timeout {timeout:g} s)"
            if not gone and quiet is None:
                self.missing_since.pop(fqn, None)
                continue
            since = self.missing_since.setdefault(fqn, now)
            if now - since >= self.grace_s or quiet is not None:
                why.append(f"{fqn}: " + ("gone from the graph" if gone else quiet or ""))
        return "; ".join(why) or None


def _external_entry(n: NodeSpec, monitor: Any, liveness: dict[str, tuple[str, str, float]]) -> dict[str, Any]:
    """What this host saw of a node another host runs."""
    entry: dict[str, Any] = {"external": True, "in_graph_at_end": None, "liveness_topic": None,
                             "last_message_age_s": None}
    if monitor is None:
        return entry
    try:
        entry["in_graph_at_end"] = n.fqn in monitor.node_names()
    except Exception:  # the monitor's node is already torn down
        pass
    live = liveness.get(n.fqn)
    if live is not None:
        entry["liveness_topic"] = live[1]
        last = monitor.last_seen.get(live[1])
        entry["last_message_age_s"] = None if last is None else round(time.monotonic() - last, 3)
    return entry


def discovery_env(discovery: str, peers: tuple[str, ...]) -> dict[str, str]:
    """The environment of every process of a run: how far DDS discovery looks, and the static
    peers it always asks (other hosts when multicast does not reach them)."""
    if discovery not in ("localhost", "subnet"):
        raise ScenarioError(f"--discovery must be localhost or subnet, got {discovery!r}")
    env = {"ROS_AUTOMATIC_DISCOVERY_RANGE": discovery.upper()}
    if peers:
        env["ROS_STATIC_PEERS"] = ";".join(peers)
    return env


def _supervise(scenario: Scenario, procs: list[ManagedProcess], monitor: Any, opts: RunOptions,
               say: Callable[[str], None], stop_signal: list[int], t_start: float,
               on_ready: Callable[[], None] = lambda: None, hosts: Hosts | None = None
               ) -> tuple[bool, str, float | None, float]:
    """Main loop; returns (ok, reason, ready_after_s, run_time_s); ``on_ready`` is called once
    the graph is ready."""
    hosts = hosts or Hosts()
    ready_at: float | None = None
    run_start: float | None = None
    sim_start: float | None = None
    next_progress = 0.0
    expected = {fqn for p in procs for fqn in p.spec.fqns} | set(hosts.external)
    ready_topics = scenario.ready_topics(load_contract())
    end = scenario.end

    def done(ok: bool, reason: str) -> tuple[bool, str, float | None, float]:
        # A run that never became ready has no ready time (not 0 s).
        return ok, reason, None if ready_at is None else ready_at - t_start, _rel(time.monotonic(), run_start)

    next_clash_check = 0.0
    clash_since: float | None = None
    while True:
        now = time.monotonic()
        if now >= next_clash_check:  # another graph of the same names, discovered late
            next_clash_check = now + 0.5
            if not _clashes(monitor, procs):
                clash_since = None
            elif clash_since is None:
                clash_since = now
            elif now - clash_since >= 1.0:
                _refuse_clashes(monitor, procs, opts.domain_id)
        if stop_signal:
            return done(False, f"interrupted by {signal.Signals(stop_signal[0]).name}")
        # Process exits: respawn with backoff, or end the run for a required node.
        for p in procs:
            if p.proc is None and p.next_start is not None and now >= p.next_start:
                say(f"respawning {p.name} (restart {p.restarts}/{p.spec.respawn_max})")
                p.start()
            code = p.poll()
            if code is None:
                continue
            if p.spec.respawn and p.restarts < p.spec.respawn_max:
                delay = p.spec.respawn_delay_s * (2 ** p.restarts)
                p.restarts += 1
                p.next_start = now + delay
                say(f"node {p.name} exited with code {code}; respawn in {delay:.2f} s")
            elif p.spec.required:
                extra = f" after {p.restarts} restart(s)" if p.spec.respawn else ""
                return done(False, f"required node {p.name} exited with code {code}{extra}")
            else:
                say(f"node {p.name} exited with code {code} (not required; run goes on)")
                # Gone for good: readiness must not wait to discover it (it may exit before
                # discovery ever saw it on a loaded machine).
                expected.difference_update(p.spec.fqns)

        if ready_at is None:
            missing = sorted(expected - monitor.node_names())
            silent = [f"{name} ({tid})" for tid, name in ready_topics if monitor.topic_count(name) == 0]
            if not missing and not silent:
                ready_at = run_start = now
                live = f", topics {', '.join(n for _, n in ready_topics)} live" if ready_topics else ""
                say(f"graph ready after {now - t_start:.2f} s: {len(expected)} nodes{live}")
                on_ready()
            elif now - t_start > scenario.ready.timeout_s:
                parts = []
                if missing:
                    parts.append("nodes not in the graph: " + ", ".join(
                        f"{m} (external: another host's)" if m in hosts.external else m for m in missing))
                if silent:
                    parts.append("topics without messages: " + ", ".join(silent))
                raise LaunchError(f"graph not ready after {scenario.ready.timeout_s:g} s — " + "; ".join(parts))
        else:
            assert run_start is not None
            elapsed = now - run_start
            if end.clock == "sim":
                if sim_start is None and monitor.sim_time_s is not None:
                    sim_start = monitor.sim_time_s
                elapsed_run = 0.0 if sim_start is None else monitor.sim_time_s - sim_start
            else:
                elapsed_run = elapsed
            lost = hosts.lost(monitor, now) if hosts.external else None
            if lost:
                return done(False, f"external node(s) lost (host gone?): {lost}")
            if ended := monitor.ended_elsewhere():
                host, ok_there, why = ended
                return done(ok_there, f"ended by {host}: {why}")
            if hosts.follower:
                pass  # the host that ends the run says when
            elif end.on_complete:
                states = {n: monitor.completed(scenario.node(n).fqn) for n in end.on_complete}
                failed = [f"{n} failed: {s[1]}" for n, s in states.items() if s is not None and not s[0]]
                if failed:
                    return done(False, "; ".join(failed))
                if all(s is not None for s in states.values()):
                    return done(True, "complete: " + "; ".join(f"{n}: {s[1]}" for n, s in states.items() if s))
            if not hosts.follower and end.duration_s is not None and elapsed_run >= end.duration_s:
                return done(True, f"duration reached ({end.duration_s:g} s {end.clock})")
            if elapsed > end.timeout_s:
                return done(False, f"timed out after {end.timeout_s:g} s wall time")
            if now >= next_progress:
                next_progress = now + opts.progress_interval_s
                say(_progress_line(scenario, procs, monitor, elapsed_run))
        monitor.new_data.wait(0.05)
        monitor.new_data.clear()


def _labels(p: ManagedProcess) -> list[str]:
    return [n.label for n in p.spec.nodes] if isinstance(p.spec, ContainerSpec) else [p.name]


def _process_entry(p: ManagedProcess, run_dir: Path, cpu: dict[str, float]) -> dict[str, Any]:
    return {"exit_code": p.last_exit_code, "exit_codes": p.exit_codes, "restarts": p.restarts, "pids": p.pids,
            "teardown_watchdog": p.teardown_watchdog,
            "required": p.spec.required, "log": str(p.log_path.relative_to(run_dir)),
            "cpu_core_fraction": cpu.get(p.name)}


def _cpu_use(procs: list[ManagedProcess], start: dict[str, tuple[int, float] | None]) -> dict[str, float]:
    """CPU per process since readiness, as a fraction of one core (a process restarted in
    between is left out: its counter began again)."""
    if "(wall)" not in start:
        return {}
    wall = time.monotonic() - start["(wall)"][1]  # type: ignore[index]
    if wall <= 0.5:
        return {}
    out = {"(orchestrator)": round((time.process_time() - start["(orchestrator)"][1]) / wall, 4)}  # type: ignore[index]
    for p in procs:
        s0, s1 = start.get(p.name), p.cpu_sample()
        if s0 is not None and s1 is not None and s0[0] == s1[0]:
            out[p.name] = round((s1[1] - s0[1]) / wall, 4)
    return out


def _rel(t: float | None, t0: float | None) -> float:
    return 0.0 if t is None or t0 is None else t - t0


def _progress_line(scenario: Scenario, procs: list[ManagedProcess], monitor: Any, t: float) -> str:
    end = scenario.end
    total = f"/{end.duration_s:g}" if end.duration_s is not None else ""
    up = sum(p.running for p in procs)
    line = f"t={t:6.2f}{total} s ({end.clock})  nodes {up}/{len(procs)} up"
    if scenario.progress_metric:
        value = monitor.flat_metrics().get(scenario.progress_metric)
        if value is not None:
            line += f"  {scenario.progress_metric}={value:.4g}"
    return line


def format_summary(summary: dict[str, Any], run_dir: Path) -> str:
    lines = [
        "─" * 60,
        f"scenario {summary['scenario']}: {'OK' if summary['ok'] else 'FAILED'} — {summary['reason']}",
        f"wall time {summary['wall_time_s']:.1f} s, ready after {summary['ready_after_s']} s",
        "nodes:",
    ]
    containers = summary.get("containers", {})
    rows = [(name, n, "") for name, n in summary["nodes"].items() if not n.get("container")]
    rows += [(name, c, f"  (container of {len(c['nodes'])} nodes)") for name, c in containers.items()]
    for name, n, what in rows:
        if n.get("external"):
            age = n.get("last_message_age_s")
            heard = "" if age is None else f", last heard {age:.1f} s before the end on {n['liveness_topic']}"
            seen = {True: "in the graph at the end", False: "gone from the graph", None: "not looked at"}
            lines.append(f"  {name:<24} external (another host): {seen[n.get('in_graph_at_end')]}{heard}")
            continue
        cpu = n.get("cpu_core_fraction")
        load = "" if cpu is None else f"  cpu {cpu * 100:5.1f} %"
        lines.append(f"  {name:<24} exit {n['exit_code']!s:<5} restarts {n['restarts']}{load}{what}")
    if summary.get("orchestrator_cpu_core_fraction") is not None:
        lines.append(f"  {'(orchestrator)':<24} cpu {summary['orchestrator_cpu_core_fraction'] * 100:.1f} % "
                     "(of one core, from readiness to the stop)")
    not_reached = summary.get("metrics_not_reached", [])
    if summary["metrics"] or not_reached:
        lines.append("metrics:")
        for k, v in summary["metrics"].items():
            lines.append(f"  {k:<32} {v:.6g}")
        for k in not_reached:  # e.g. a settling time the run never reached
            lines.append(f"  {k:<32} not reached")
    if summary.get("expectations"):
        lines.append("expectations:")
        lines.extend(format_results(summary["expectations"]))
    contract = summary.get("contract", {})
    if contract.get("violations"):
        lines.append(f"contract: {len(contract['violations'])} contradiction(s) in the running graph (above)")
    if summary["artefacts"]:
        lines.append(f"artefacts: {', '.join(summary['artefacts'])}")
    lines.append(f"run directory: {run_dir}")
    lines.append("─" * 60)
    return "\n".join(lines)

