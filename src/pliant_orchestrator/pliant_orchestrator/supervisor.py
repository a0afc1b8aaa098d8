"""The supervisor of a started run: a state machine over its processes and what the graph shows.

Phases: ``starting`` (the processes are up, the graph not yet ready) → ``running`` (every
node in the graph and every ready topic live) → ``ended`` (an :class:`Outcome`). Each
:meth:`Supervisor.step` looks once, at a given monotonic time, so that the rules can be
tested without a clock or a graph:

- a process that exits is respawned after ``respawn_delay_s · 2^restarts`` while it has
  restarts left; otherwise a required one ends the run (not ok) and another is left out of
  readiness;
- ready: every expected node in the graph, a message on every ready topic and every
  ``ready_metrics`` at 1 (a recording run: the recorder's ``bag_ready``, once its bag holds
  each ready topic), within the scenario's ``ready.timeout_s`` (else :class:`LaunchError`,
  naming what was missing);
- running: the end rules in order — an external host lost, the run ended by another host,
  the ``on_complete`` nodes' verdicts, the ``duration_s`` reached (on the scenario's clock),
  the ``timeout_s`` of wall time; a progress line every ``progress_interval_s``;
- at any time: a stop signal ends the run (interrupted), and another graph on the same
  domain that shows this run's node names for a second refuses it (:class:`DomainBusyError`).
"""

from __future__ import annotations

import signal
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from enum import Enum
from typing import Protocol

from pliant_orchestrator.errors import DomainBusyError, LaunchError
from pliant_orchestrator.scenario import ProcessSpec, Scenario


class MonitorView(Protocol):
    """What the supervisor reads of the graph (:class:`pliant_orchestrator.monitor.GraphMonitor`)."""

    sim_time_s: float | None
    last_seen: dict[str, float]
    new_data: threading.Event

    def node_names(self) -> set[str]: ...
    def node_name_counts(self) -> dict[str, int]: ...
    def topic_count(self, name: str) -> int: ...
    def flat_metrics(self) -> dict[str, float]: ...
    def completed(self, node_fqn: str) -> tuple[bool, str] | None: ...
    def ended_elsewhere(self) -> tuple[str, bool, str] | None: ...


class Supervised(Protocol):
    """What the supervisor needs of a process (:class:`pliant_orchestrator.launcher.ManagedProcess`)."""

    spec: ProcessSpec
    restarts: int
    next_start: float | None
    pids: list[int]

    @property
    def name(self) -> str: ...
    @property
    def running(self) -> bool: ...
    @property
    def proc(self) -> object | None: ...
    def start(self) -> None: ...
    def poll(self) -> int | None: ...


class Phase(Enum):
    STARTING = "starting"
    RUNNING = "running"
    ENDED = "ended"


@dataclass(frozen=True)
class Outcome:
    ok: bool
    reason: str
    ready_after_s: float | None  # None: the graph never became ready
    run_time_s: float  # wall time from readiness to the end (0 when never ready)


def silence_timeout(rate_hz: float) -> float:
    """How long a periodic topic may be silent before its publisher counts as gone, s."""
    return max(1.0, 10.0 / rate_hz)


def clashes(monitor: MonitorView, procs: Sequence[Supervised]) -> list[str]:
    """This run's node names that discovery sees more often than this run started them (every
    incarnation counts: a respawned node's killed predecessor stays in the graph until its
    lease ends)."""
    counts = monitor.node_name_counts()
    mine: dict[str, int] = {}
    for p in procs:
        for fqn in p.spec.fqns:
            mine[fqn] = mine.get(fqn, 0) + len(p.pids)
    return sorted(fqn for p in procs for fqn in p.spec.fqns if counts.get(fqn, 0) > mine.get(fqn, 0))


def refuse_clashes(monitor: MonitorView, procs: Sequence[Supervised], domain_id: int) -> None:
    if clash := clashes(monitor, procs):
        raise DomainBusyError(f"ROS_DOMAIN_ID={domain_id} already runs node(s) of this scenario: "
                              f"{', '.join(clash)} (another run?): choose another --domain-id")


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

    def lost(self, monitor: MonitorView, now: float) -> str | None:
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


class Supervisor:
    """Supervises started processes until the run ends (see the module's rules)."""

    CLASH_CHECK_S = 0.5  # how often the graph is looked at for another run's nodes
    CLASH_GRACE_S = 1.0  # how long a clash must last before the run is refused

    def __init__(self, scenario: Scenario, procs: Sequence[Supervised], monitor: MonitorView, *,
                 say: Callable[[str], None], t_start: float, ready_topics: list[tuple[str, str]],
                 domain_id: int, progress_interval_s: float = 2.0,
                 on_ready: Callable[[], None] = lambda: None, hosts: Hosts | None = None,
                 stopped: Callable[[], int | None] = lambda: None, ready_metrics: Sequence[str] = ()) -> None:
        self.scenario = scenario
        self.procs = procs
        self.monitor = monitor
        self.say = say
        self.t_start = t_start
        self.ready_topics = ready_topics
        self.ready_metrics = tuple(ready_metrics)  # metrics that must be 1 first (the recorder's bag_ready)
        self.domain_id = domain_id
        self.progress_interval_s = progress_interval_s
        self.on_ready = on_ready
        self.hosts = hosts or Hosts()
        self.stopped = stopped  # the stop signal received (None: none): the run ends at the next step
        self.expected = {fqn for p in procs for fqn in p.spec.fqns} | set(self.hosts.external)
        self.phase = Phase.STARTING
        self.outcome: Outcome | None = None
        self.ready_at: float | None = None
        self.sim_start: float | None = None
        self.next_progress = 0.0
        self.next_clash_check = 0.0
        self.clash_since: float | None = None

    def run(self) -> Outcome:
        """Step until the run ends, waking on the graph's news (or every 50 ms)."""
        while True:
            outcome = self.step(time.monotonic())
            if outcome is not None:
                return outcome
            self.monitor.new_data.wait(0.05)
            self.monitor.new_data.clear()

    def step(self, now: float) -> Outcome | None:
        """One look at the processes and the graph at ``now``; the outcome once the run ended."""
        if self.outcome is not None:
            return self.outcome
        self._check_clashes(now)
        if (sig := self.stopped()) is not None:
            return self._end(now, False, f"interrupted by {signal.Signals(sig).name}")
        ended = self._processes(now)
        if ended is not None:
            return self._end(now, False, ended)
        if self.phase is Phase.STARTING:
            self._starting(now)
            return None
        verdict = self._running(now)
        return None if verdict is None else self._end(now, *verdict)

    def _end(self, now: float, ok: bool, reason: str) -> Outcome:
        ready = None if self.ready_at is None else self.ready_at - self.t_start
        run_time = 0.0 if self.ready_at is None else now - self.ready_at
        self.phase = Phase.ENDED
        self.outcome = Outcome(ok, reason, ready, run_time)
        return self.outcome

    def _check_clashes(self, now: float) -> None:
        """Another graph of the same names, discovered late: refused once it lasts."""
        if now < self.next_clash_check:
            return
        self.next_clash_check = now + self.CLASH_CHECK_S
        if not clashes(self.monitor, self.procs):
            self.clash_since = None
        elif self.clash_since is None:
            self.clash_since = now
        elif now - self.clash_since >= self.CLASH_GRACE_S:
            refuse_clashes(self.monitor, self.procs, self.domain_id)

    def _processes(self, now: float) -> str | None:
        """Respawns due and exits seen; why the run ends when a required node is gone for good."""
        for p in self.procs:
            if p.proc is None and p.next_start is not None and now >= p.next_start:
                self.say(f"respawning {p.name} (restart {p.restarts}/{p.spec.respawn_max})")
                p.start()
            code = p.poll()
            if code is None:
                continue
            if p.spec.respawn and p.restarts < p.spec.respawn_max:
                delay = p.spec.respawn_delay_s * (2 ** p.restarts)
                p.restarts += 1
                p.next_start = now + delay
                self.say(f"node {p.name} exited with code {code}; respawn in {delay:.2f} s")
            elif p.spec.required:
                extra = f" after {p.restarts} restart(s)" if p.spec.respawn else ""
                return f"required node {p.name} exited with code {code}{extra}"
            else:
                self.say(f"node {p.name} exited with code {code} (not required; run goes on)")
                # Gone for good: readiness must not wait to discover it (it may exit before
                # discovery ever saw it on a loaded machine).
                self.expected.difference_update(p.spec.fqns)
        return None

    def _starting(self, now: float) -> None:
        missing = sorted(self.expected - self.monitor.node_names())
        silent = [f"{name} ({tid})" for tid, name in self.ready_topics if self.monitor.topic_count(name) == 0]
        metrics = self.monitor.flat_metrics() if self.ready_metrics else {}
        unmet = [m for m in self.ready_metrics if metrics.get(m) != 1.0]
        if not missing and not silent and not unmet:
            self.ready_at = now
            self.phase = Phase.RUNNING
            live = f", topics {', '.join(n for _, n in self.ready_topics)} live" if self.ready_topics else ""
            self.say(f"graph ready after {now - self.t_start:.2f} s: {len(self.expected)} nodes{live}")
            self.on_ready()
        elif now - self.t_start > self.scenario.ready.timeout_s:
            parts = []
            if missing:
                parts.append("nodes not in the graph: " + ", ".join(
                    f"{m} (external: another host's)" if m in self.hosts.external else m for m in missing))
            if silent:
                parts.append("topics without messages: " + ", ".join(silent))
            if unmet:
                parts.append("not yet 1: " + ", ".join(unmet) + " (bag_ready: the recorder has not had a message "
                             "on every ready topic; see logs/recorder.log)")
            raise LaunchError(f"graph not ready after {self.scenario.ready.timeout_s:g} s — " + "; ".join(parts))

    def _running(self, now: float) -> tuple[bool, str] | None:
        assert self.ready_at is not None
        end = self.scenario.end
        elapsed = now - self.ready_at
        if end.clock == "sim":
            if self.sim_start is None and self.monitor.sim_time_s is not None:
                self.sim_start = self.monitor.sim_time_s
            sim_now = self.monitor.sim_time_s
            elapsed_run = 0.0 if self.sim_start is None or sim_now is None else sim_now - self.sim_start
        else:
            elapsed_run = elapsed
        hosts = self.hosts
        lost = hosts.lost(self.monitor, now) if hosts.external else None
        if lost:
            return False, f"external node(s) lost (host gone?): {lost}"
        if ended := self.monitor.ended_elsewhere():
            host, ok_there, why = ended
            return ok_there, f"ended by {host}: {why}"
        if not hosts.follower and end.on_complete:  # a follower: the host that ends the run says when
            states = {n: self.monitor.completed(self.scenario.node(n).fqn) for n in end.on_complete}
            failed = [f"{n} failed: {s[1]}" for n, s in states.items() if s is not None and not s[0]]
            if failed:
                return False, "; ".join(failed)
            if all(s is not None for s in states.values()):
                return True, "complete: " + "; ".join(f"{n}: {s[1]}" for n, s in states.items() if s)
        if not hosts.follower and end.duration_s is not None and elapsed_run >= end.duration_s:
            return True, f"duration reached ({end.duration_s:g} s {end.clock})"
        if elapsed > end.timeout_s:
            return False, f"timed out after {end.timeout_s:g} s wall time"
        if now >= self.next_progress:
            self.next_progress = now + self.progress_interval_s
            self.say(self.progress_line(elapsed_run))
        return None

    def progress_line(self, t: float) -> str:
        end = self.scenario.end
        total = f"/{end.duration_s:g}" if end.duration_s is not None else ""
        up = sum(p.running for p in self.procs)
        line = f"t={t:6.2f}{total} s ({end.clock})  nodes {up}/{len(self.procs)} up"
        metric = self.scenario.progress_metric
        if metric:
            value = self.monitor.flat_metrics().get(metric)
            if value is not None:
                line += f"  {metric}={value:.4g}"
        return line
