"""The supervisor's rules, stepped at chosen times against a fake graph and fake processes:
readiness, its time-out, respawn with backoff, required and optional exits, the end rules,
a stop signal and another run's nodes on the domain. No clock, no DDS, no process."""

from __future__ import annotations

import signal
import threading
from dataclasses import dataclass, field

import pytest

from pliant_orchestrator.errors import DomainBusyError, LaunchError
from pliant_orchestrator.scenario import EndSpec, NodeSpec, ReadySpec, Scenario
from pliant_orchestrator.supervisor import Hosts, Outcome, Phase, Supervisor, silence_timeout


@dataclass
class FakeMonitor:
    nodes: set[str] = field(default_factory=set)
    extra_names: dict[str, int] = field(default_factory=dict)  # names another graph also shows
    topics: dict[str, int] = field(default_factory=dict)
    done: dict[str, tuple[bool, str]] = field(default_factory=dict)
    sim_time_s: float | None = None
    last_seen: dict[str, float] = field(default_factory=dict)
    new_data: threading.Event = field(default_factory=threading.Event)
    elsewhere: tuple[str, bool, str] | None = None
    metrics: dict[str, float] = field(default_factory=lambda: {"rms": 0.5})

    def node_names(self) -> set[str]:
        return set(self.nodes)

    def node_name_counts(self) -> dict[str, int]:
        return {n: 1 + self.extra_names.get(n, 0) for n in self.nodes}

    def topic_count(self, name: str) -> int:
        return self.topics.get(name, 0)

    def flat_metrics(self) -> dict[str, float]:
        return dict(self.metrics)

    def completed(self, node_fqn: str) -> tuple[bool, str] | None:
        return self.done.get(node_fqn)

    def ended_elsewhere(self) -> tuple[str, bool, str] | None:
        return self.elsewhere


@dataclass
class FakeProcess:
    spec: NodeSpec
    restarts: int = 0
    next_start: float | None = None
    pids: list[int] = field(default_factory=lambda: [1])
    proc: object | None = "running"
    exit_now: int | None = None  # the exit code the next poll reports
    starts: int = 0

    @property
    def name(self) -> str:
        return self.spec.label

    @property
    def running(self) -> bool:
        return self.proc is not None

    def start(self) -> None:
        self.starts += 1
        self.proc = "running"
        self.next_start = None
        self.pids.append(len(self.pids) + 1)

    def poll(self) -> int | None:
        code, self.exit_now = self.exit_now, None
        if code is not None:
            self.proc = None
        return code


def scenario(*nodes: NodeSpec, end: EndSpec | None = None, ready_timeout_s: float = 10.0) -> Scenario:
    return Scenario(name="t", description="", nodes=nodes, ready=ReadySpec(timeout_s=ready_timeout_s),
                    end=end or EndSpec(duration_s=5.0), record={}, progress_metric="rms")


def make(*nodes: NodeSpec, end: EndSpec | None = None, ready_topics: list[tuple[str, str]] | None = None,
         stopped: int | None = None, hosts: Hosts | None = None, ready_timeout_s: float = 10.0,
         ready_metrics: tuple[str, ...] = ()) -> tuple[Supervisor, FakeMonitor, list[FakeProcess], list[str]]:
    procs = [FakeProcess(n) for n in nodes]
    monitor = FakeMonitor()
    said: list[str] = []
    sup = Supervisor(scenario(*nodes, end=end, ready_timeout_s=ready_timeout_s), procs, monitor, say=said.append,
                     t_start=100.0, ready_topics=ready_topics or [], domain_id=7, hosts=hosts,
                     stopped=lambda: stopped, ready_metrics=ready_metrics)
    return sup, monitor, procs, said


A = NodeSpec(name="a", package="p", executable="a")
B = NodeSpec(name="b", package="p", executable="b", required=False)


def test_ready_once_every_node_is_in_the_graph_and_every_ready_topic_live() -> None:
    readied: list[float] = []
    sup, monitor, _, said = make(A, ready_topics=[("object_state", "/object/state")])
    sup.on_ready = lambda: readied.append(1.0)
    assert sup.step(100.5) is None and sup.phase is Phase.STARTING
    monitor.nodes = {"/a"}
    assert sup.step(101.0) is None and sup.phase is Phase.STARTING  # the topic is still silent
    monitor.topics["/object/state"] = 1
    assert sup.step(101.5) is None and sup.phase is Phase.RUNNING
    assert readied == [1.0] and "graph ready after 1.50 s: 1 nodes, topics /object/state live" in said
    sup.step(102.0)
    assert readied == [1.0]  # once


def test_not_ready_in_time_names_what_was_missing() -> None:
    sup, monitor, _, _ = make(A, B, ready_topics=[("object_state", "/object/state")], ready_timeout_s=10.0)
    monitor.nodes = {"/a"}
    assert sup.step(109.9) is None
    with pytest.raises(LaunchError, match=r"not ready after 10 s — nodes not in the graph: /b; "
                                          r"topics without messages: /object/state \(object_state\)"):
        sup.step(110.1)


def test_a_recording_run_is_ready_only_once_the_bag_holds_every_ready_topic() -> None:
    # A loaded run's recorder matched the simulator 2.8 s after its resume: the bag lacked the
    # state the planner planned from, and its replay planned something else.
    readied: list[float] = []
    sup, monitor, _, _ = make(A, ready_topics=[("object_state", "/object/state")], ready_metrics=("bag_ready",))
    sup.on_ready = lambda: readied.append(1.0)
    monitor.nodes, monitor.topics["/object/state"] = {"/a"}, 1
    assert sup.step(101.0) is None and sup.phase is Phase.STARTING and not readied  # no word from the recorder
    monitor.metrics["bag_ready"] = 0.0
    assert sup.step(101.5) is None and sup.phase is Phase.STARTING
    monitor.metrics["bag_ready"] = 1.0
    assert sup.step(102.0) is None and sup.phase is Phase.RUNNING and readied == [1.0]
    sup, monitor, _, _ = make(A, ready_metrics=("bag_ready",), ready_timeout_s=10.0)
    monitor.nodes = {"/a"}
    with pytest.raises(LaunchError, match=r"not ready after 10 s — not yet 1: bag_ready \(bag_ready: the recorder "
                                          r"has not had a message on every ready topic"):
        sup.step(110.1)


def test_a_respawned_node_waits_its_backoff_and_the_run_ends_when_restarts_run_out() -> None:
    spawny = NodeSpec(name="a", package="p", executable="a", respawn=True, respawn_max=2, respawn_delay_s=0.5)
    sup, monitor, (p,), said = make(spawny)
    monitor.nodes = {"/a"}
    sup.step(101.0)
    p.exit_now = -9
    assert sup.step(102.0) is None and p.next_start == 102.5 and p.restarts == 1
    assert sup.step(102.4) is None and p.starts == 0  # not before its delay
    sup.step(102.5)
    assert p.starts == 1
    p.exit_now = 1
    sup.step(103.0)
    assert p.next_start == 104.0 and p.restarts == 2  # the delay doubles
    sup.step(104.0)
    p.exit_now = 1
    out = sup.step(104.5)
    assert out == Outcome(False, "required node a exited with code 1 after 2 restart(s)", 1.0, 3.5)
    assert "node a exited with code -9; respawn in 0.50 s" in said


def test_an_optional_node_that_exits_before_discovery_is_not_waited_for() -> None:
    sup, monitor, (_, pb), said = make(A, B)
    monitor.nodes = {"/a"}
    pb.exit_now = 0
    assert sup.step(100.2) is None and sup.phase is Phase.RUNNING  # the exit is seen, then readiness
    assert "node b exited with code 0 (not required; run goes on)" in said


def test_the_end_rules_in_order() -> None:
    # on_complete: a failed verdict ends the run at once, not ok
    sup, monitor, _, _ = make(A, end=EndSpec(on_complete=("a",), timeout_s=60.0))
    monitor.nodes = {"/a"}
    sup.step(101.0)
    monitor.done["/a"] = (False, "planner failed")
    assert sup.step(102.0) == Outcome(False, "a failed: planner failed", 1.0, 1.0)
    # ... and a complete one, ok
    sup, monitor, _, _ = make(A, end=EndSpec(on_complete=("a",), timeout_s=60.0))
    monitor.nodes = {"/a"}
    sup.step(101.0)
    monitor.done["/a"] = (True, "goal reached")
    assert sup.step(102.0) == Outcome(True, "complete: a: goal reached", 1.0, 1.0)
    # duration on the sim clock: from the first sim time seen after readiness
    sup, monitor, _, _ = make(A, end=EndSpec(duration_s=5.0, clock="sim", timeout_s=60.0))
    monitor.nodes = {"/a"}
    sup.step(101.0)
    monitor.sim_time_s = 2.0
    assert sup.step(102.0) is None
    monitor.sim_time_s = 6.9
    assert sup.step(103.0) is None
    monitor.sim_time_s = 7.0
    out = sup.step(150.0)
    assert out is not None and out.ok and out.reason == "duration reached (5 s sim)"
    # a wall-time-out: not ok
    sup, monitor, _, _ = make(A, end=EndSpec(on_complete=("a",), timeout_s=30.0))
    monitor.nodes = {"/a"}
    sup.step(101.0)
    assert sup.step(131.0) is None
    assert sup.step(131.1) == Outcome(False, "timed out after 30 s wall time", 1.0, pytest.approx(30.1))
    # another host ended it: its verdict
    sup, monitor, _, _ = make(A)
    monitor.nodes = {"/a"}
    sup.step(101.0)
    monitor.elsewhere = ("host2", True, "complete")
    assert sup.step(101.5) == Outcome(True, "ended by host2: complete", 1.0, 0.5)


def test_the_outcome_stays_once_ended_and_progress_is_printed_while_running() -> None:
    sup, monitor, _, said = make(A, end=EndSpec(duration_s=5.0, timeout_s=60.0))
    monitor.nodes = {"/a"}
    sup.step(101.0)
    sup.step(101.5)
    assert any(line.startswith("t=  0.50/5 s (wall)  nodes 1/1 up  rms=0.5") for line in said)
    first = sup.step(106.0)
    assert first is not None and sup.phase is Phase.ENDED
    assert sup.step(200.0) is first


def test_a_stop_signal_ends_the_run_at_the_next_step_even_before_readiness() -> None:
    sup, _, _, _ = make(A, stopped=signal.SIGINT)
    assert sup.step(100.1) == Outcome(False, "interrupted by SIGINT", None, 0.0)


def test_another_graph_showing_this_runs_names_for_a_second_is_refused() -> None:
    sup, monitor, _, _ = make(A)
    monitor.nodes = {"/a"}
    monitor.extra_names = {"/a": 1}
    sup.step(100.0)
    sup.step(100.5)  # seen twice, 0.5 s apart: not yet
    with pytest.raises(DomainBusyError, match=r"ROS_DOMAIN_ID=7 already runs node\(s\) of this scenario: /a"):
        sup.step(101.0)
    # a clash that goes away (a respawned node's predecessor leaving the graph) is forgiven
    sup, monitor, _, _ = make(A)
    monitor.nodes = {"/a"}
    monitor.extra_names = {"/a": 1}
    sup.step(100.0)
    monitor.extra_names = {}
    sup.step(100.5)
    monitor.extra_names = {"/a": 1}
    assert sup.step(101.0) is None and sup.step(101.2) is None


def test_an_external_node_silent_past_its_timeout_ends_the_run() -> None:
    hosts = Hosts(external=["/far"], liveness={"/far": ("needle_pose", "/needle/pose", 100.0)}, grace_s=3.0)
    sup, monitor, _, _ = make(A, hosts=hosts)
    monitor.nodes = {"/a", "/far"}
    monitor.last_seen["/needle/pose"] = 100.9
    sup.step(101.0)
    assert sup.phase is Phase.RUNNING
    assert sup.step(101.5) is None
    timeout = silence_timeout(100.0)
    out = sup.step(100.9 + timeout + 0.1)
    assert out is not None and not out.ok
    assert out.reason.startswith("external node(s) lost (host gone?): /far: no message on /needle/pose for 1.1 s")
