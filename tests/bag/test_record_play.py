"""Recorder and player in their own processes, through real DDS: a closed bag after SIGINT,
a recoverable one after SIGKILL, topics that appear later, the real rosbag2 bags played byte
for byte with their timing, recorded QoS (late joiners of transient_local topics), pause /
step / resume and /clock."""

from __future__ import annotations

import itertools
import json
import signal
import sqlite3
from collections.abc import Callable
from contextlib import closing
from pathlib import Path

import numpy as np
import pytest
from rclpy.duration import Duration
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Header, String

from pliant_bag.info import info
from pliant_bag.reader import decode, messages
from pliant_bag.reindex import reindex
from pliant_bag.types import typestore
from pliant_bag.writer import BagWriter
from pliant_nodes import conversions as cv
from pliant_orchestrator.launcher import ManagedProcess
from pliant_orchestrator.scenario import NodeSpec
from pliant_orchestrator.testing import Graph, call_trigger, wait_until

pytestmark = pytest.mark.graph


def recorder(out: Path, **params: object) -> NodeSpec:
    return NodeSpec(name="recorder", package="pliant_bag", executable="recorder",
                    parameters={"output": str(out), "scan_period_s": 0.1, **params})


def player(bag: Path, **params: object) -> NodeSpec:
    return NodeSpec(name="player", package="pliant_bag", executable="player",
                    parameters={"bag": str(bag), "delay_s": 0.5, **params})


def probe(namespace: str = "") -> NodeSpec:
    return NodeSpec(name="pliant_probe", package="pliant_nodes", executable="pliant_probe", namespace=namespace,
                    parameters={"rate_hz": 50.0})


def ended(proc: ManagedProcess, timeout_s: float) -> int | None:
    """The exit code once the process ended within the timeout, else None."""
    wait_until(lambda: proc.poll() is not None or proc.last_exit_code is not None, timeout_s)
    return proc.last_exit_code


def beats(path: Path, topic: str) -> list[int]:
    return [int(decode(c, d).frame_id) for c, _, d in messages(path, [topic])]


def test_recorder_closes_a_valid_bag_on_sigint_and_picks_up_late_topics(graph: Graph, tmp_path: Path) -> None:
    seen = graph.collect(Header, "/probe/heartbeat", 100)
    graph.start(probe())
    rec = graph.start(recorder(tmp_path / "bag", custom_data=json.dumps({"pliant.scenario": "test"})))
    assert wait_until(lambda: graph.node.count_subscribers("/probe/heartbeat") >= 2, 20), "recorder subscribed"
    graph.start(probe("late"))
    assert wait_until(lambda: graph.node.count_subscribers("/late/probe/heartbeat") >= 1, 20), "late topic picked up"
    n = len(seen)
    # 3 s of heartbeats: discovery seen from this process is not the recorder's reader matched
    # to the probe's writer (a CI run once had the recorder record nothing of it in 1 s).
    assert wait_until(lambda: len(seen) > n + 150, 20)
    rec.send(signal.SIGINT)
    assert ended(rec, 15) == 0
    i = info(tmp_path / "bag")
    assert i.storage == "mcap" and i.custom["pliant.scenario"] == "test"
    got = beats(tmp_path / "bag", "/probe/heartbeat")
    assert len(got) > 50 and got == list(range(got[0], got[0] + len(got))), "no message dropped"
    assert len(beats(tmp_path / "bag", "/late/probe/heartbeat")) > 10
    counts = json.loads(i.custom["pliant.counts"])
    assert counts["/probe/heartbeat"]["recorded"] == len(got) and counts["/probe/heartbeat"]["lost"] == 0
    # samples the middleware calls lost before the match are beats published before the first recorded one
    assert 0 <= counts["/probe/heartbeat"]["lost_before_first"] <= got[0] - 1
    qos = next(t.qos for t in i.topics if t.name == "/probe/heartbeat")
    assert qos.startswith("reliable/volatile"), "the publisher's offered QoS is stored"
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    with (tmp_path / "bag" / "bag.mcap").open("rb") as fh:  # an independent reader: same values
        independent = [int(dec.frame_id) for _, ch, _, dec in make_reader(
            fh, decoder_factories=[DecoderFactory()]).iter_decoded_messages() if ch.topic == "/probe/heartbeat"]
    assert independent == got


def test_recorder_takes_what_is_queued_before_it_closes(graph: Graph, tmp_path: Path) -> None:
    # A burst published just before the stop sits in the recorder's reader queue when SIGINT
    # comes: it must reach the bag (a loaded recorder once lost the last 2.3 s of a needle run).
    qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
    pub = graph.node.create_publisher(Header, "/burst/beat", qos)
    # take_batch 0: one message per executor wait, so the burst is still queued at the stop.
    rec = graph.start(recorder(tmp_path / "bag", topics="/burst/beat", take_batch=0))
    assert wait_until(lambda: graph.node.count_subscribers("/burst/beat") >= 1, 20), "recorder subscribed"
    frame = itertools.count()
    for _ in range(100):  # 2 s of 50 Hz beats first: the match both ways, whatever the load
        pub.publish(Header(frame_id=str(next(frame))))
        wait_until(lambda: False, 0.02, poll_s=0.02)
    first_burst = next(frame)
    for k in range(first_burst, first_burst + 900):
        pub.publish(Header(frame_id=str(k)))
    # publish() returning is not delivery: under load the transport dropped part of a burst
    # and the writer repaired it only at its next heartbeat, after the recorder had stopped
    # (1 of 10 loaded runs: the bag ended 6 beats into the burst). Once the recorder's reader
    # has acknowledged every beat the burst is in its queue, which is what this test is about.
    assert pub.wait_for_all_acked(Duration(seconds=20)), "the recorder's reader acknowledged the burst"
    rec.send(signal.SIGINT)
    assert ended(rec, 15) == 0
    got = beats(tmp_path / "bag", "/burst/beat")
    assert got[-900:] == list(range(first_burst, first_burst + 900)), "the whole burst, in order"
    assert got == list(range(got[0], first_burst + 900)), "nothing lost before it either"


def test_recorder_says_bag_ready_once_each_ready_topic_is_in_the_bag(graph: Graph, tmp_path: Path) -> None:
    # The orchestrator resumes a paused simulator only on this word: a loaded run's recorder
    # once matched the simulator 2.8 s after the resume, and its bag lacked the run's start.
    from diagnostic_msgs.msg import DiagnosticStatus

    from pliant_orchestrator.testing import contract_qos

    metrics = graph.collect(DiagnosticStatus, "/pliant/metrics", contract_qos("run_metrics"))
    qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
    first, second = (graph.node.create_publisher(Header, f"/ready/{n}", qos) for n in ("first", "second"))
    rec = graph.start(recorder(tmp_path / "bag", topics="/ready/first,/ready/second,/other",
                               ready_topics="/ready/first,/ready/second,/not/recorded"))

    def said() -> list[float]:
        return [float(kv.value) for m in list(metrics) if m.name == "/recorder" for kv in m.values
                if kv.key == "bag_ready"]

    assert wait_until(lambda: first.get_subscription_count() >= 1 and second.get_subscription_count() >= 1, 20)
    first.publish(Header(frame_id="1"))
    assert not wait_until(lambda: bool(said()), 1.5), "one ready topic has no message yet"
    second.publish(Header(frame_id="2"))
    assert wait_until(lambda: said() == [1.0], 15), "bag_ready once both are in (an unrecorded one is not waited for)"
    rec.send(signal.SIGINT)
    assert ended(rec, 15) == 0
    assert beats(tmp_path / "bag", "/ready/first") == [1] and beats(tmp_path / "bag", "/ready/second") == [2]


def committed(bag: Path) -> int:
    """Messages committed so far in a sqlite3 bag being written (read only, as another reader)."""
    total = 0
    for db in bag.glob("*.db3"):
        try:
            with closing(sqlite3.connect(f"file:{db}?mode=ro", uri=True, timeout=1.0)) as con:
                total += int(con.execute("SELECT COUNT(*) FROM messages").fetchone()[0])
        except sqlite3.Error:  # not created or not initialised yet
            pass
    return total


def test_recorder_killed_leaves_a_bag_that_reindex_recovers(graph: Graph, tmp_path: Path) -> None:
    seen = graph.collect(Header, "/probe/heartbeat", 100)
    graph.start(probe())
    rec = graph.start(recorder(tmp_path / "bag", storage="sqlite3"))
    assert wait_until(lambda: graph.node.count_subscribers("/probe/heartbeat") >= 2, 20)
    n = len(seen)
    assert wait_until(lambda: len(seen) > n + 120, 10)  # > 2 s at 50 Hz
    # ... and what the recorder committed (a loaded recorder can start receiving late).
    assert wait_until(lambda: committed(tmp_path / "bag") >= 50, 20), "the recorder committed heartbeats"
    rec.send(signal.SIGKILL)
    assert ended(rec, 10) == -signal.SIGKILL
    r = reindex(tmp_path / "bag")
    got = beats(tmp_path / "bag", "/probe/heartbeat")
    assert r.topics["/probe/heartbeat"][1] == len(got) >= 50
    assert got == list(range(got[0], got[0] + len(got)))


def test_player_plays_a_real_bag_byte_for_byte_with_its_timing(graph: Graph, realbag: Callable[[str], Path]) -> None:
    bag = realbag("sqlite3_talker")
    recorded = [(t, bytes(d)) for _, t, d in messages(bag, ["/topic"])]
    got: list[tuple[int, bytes]] = []
    # The middleware's reception time: this test process's own executor may run late.
    graph.node.create_subscription(String, "/topic", lambda d, info: got.append(
        (int(info["received_timestamp"]), bytes(d))), 100, raw=True)
    proc = graph.start(player(bag, rate=4.0, topics="/topic", wait_for_subscribers=1))
    assert wait_until(lambda: len(got) == 10, 20), f"received {len(got)} of 10"
    assert [d for _, d in got] == [d for _, d in recorded], "the recorded bytes, unchanged"
    # Each message against the recorded schedule ÷ rate (0.5 s apart → 125 ms), anchored at the
    # earliest: the VM stalls a process for 25-150 ms now and then (once 200 ms: one message
    # late, the next two on time again), so the typical lateness must be small and the worst
    # bounded; messages sent as they are read, without timing, fail the span.
    want = (np.array([t for t, _ in recorded]) - recorded[0][0]) / 4.0
    late = np.array([t for t, _ in got]) - got[0][0] - want
    late -= late.min()
    assert np.median(late) < 20e6, f"timing kept (÷ rate): median lateness {np.median(late) * 1e-6:.1f} ms"
    assert late.max() < 300e6, f"worst lateness {late.max() * 1e-6:.1f} ms"
    span = got[-1][0] - got[0][0]
    assert abs(span - want[-1]) < 300e6, f"played over {span * 1e-9:.3f} s; recorded ÷ rate {want[-1] * 1e-9:.3f} s"
    assert ended(proc, 10) == 0, "ends when played"


def clock_bag(path: Path) -> Path:
    """A bag that recorded /clock beside a topic, as a sim-time Pliant run's does."""
    s = typestore()
    w = BagWriter(path)
    w.add("/clock", "rosgraph_msgs/msg/Clock")
    w.add("/tick", "std_msgs/msg/String")
    for k in range(20):
        t = 5 * 10**9 + k * 10_000_000
        w.write("/clock", t, bytes(s.serialize_cdr(s.types["rosgraph_msgs/msg/Clock"](
            clock=s.types["builtin_interfaces/msg/Time"](sec=t // 10**9, nanosec=t % 10**9)),
            "rosgraph_msgs/msg/Clock")))
        w.write("/tick", t, bytes(s.serialize_cdr(s.types["std_msgs/msg/String"](data=str(k)), "std_msgs/msg/String")))
    w.close()
    return path


def test_clock_on_a_bag_that_recorded_clock_is_refused_not_doubled(graph: Graph, tmp_path: Path) -> None:
    # It used to publish the player's /clock beside the bag's: two clocks on one topic.
    bag = clock_bag(tmp_path / "clocked")
    proc = graph.start(NodeSpec(name="player", package="pliant_bag", executable="player",
                                parameters={"bag": str(bag), "clock": True}))
    assert ended(proc, 20) == 2
    log = proc.log_path.read_text()
    assert "the bag recorded /clock" in log and "--exclude '^/clock$'" in log, log[-1500:]
    # Without the bag's /clock the player's own is the only one.
    proc = graph.start(NodeSpec(name="player_own_clock", package="pliant_bag", executable="player",
                                parameters={"bag": str(bag), "clock": True, "exclude": "^/clock$", "rate": 5.0}))
    assert ended(proc, 20) == 0, proc.log_path.read_text()[-1500:]
    assert "played 20 messages" in proc.log_path.read_text()


def test_player_refuses_a_bag_with_nothing_it_can_play(graph: Graph, realbag: Callable[[str], Path]) -> None:
    proc = graph.start(player(realbag("mcap_cdr_test")))
    assert ended(proc, 20) == 2
    log = proc.log_path.read_text()
    assert "test_msgs/msg/Arrays" in log and "no topic to play" in log


def latched_bag(path: Path) -> Path:
    latched = Qos(history=QosHistory.KEEP_LAST, depth=1, reliability=QosReliability.RELIABLE,
                  durability=QosDurability.TRANSIENT_LOCAL, deadline=QosTime(0, 0), lifespan=QosTime(0, 0),
                  liveliness=QosLiveliness.AUTOMATIC, liveliness_lease_duration=QosTime(0, 0),
                  avoid_ros_namespace_conventions=False)
    s = typestore()
    w = BagWriter(path)
    w.add("/plan", "std_msgs/msg/String", [latched])
    w.add("/tick", "std_msgs/msg/String")
    t0 = 5 * 10**9
    w.write("/plan", t0, bytes(s.serialize_cdr(s.types["std_msgs/msg/String"](data="the plan"), "std_msgs/msg/String")))
    for k in range(50):
        w.write("/tick", t0 + (k + 1) * 20_000_000,
                bytes(s.serialize_cdr(s.types["std_msgs/msg/String"](data=str(k)), "std_msgs/msg/String")))
    w.close()
    return path




def test_player_qos_services_and_clock(graph: Graph, tmp_path: Path) -> None:
    bag = latched_bag(tmp_path / "bag")
    ticks = graph.collect(String, "/tick", 100)
    clock = graph.collect(Clock, "/clock", 100)
    graph.start(player(bag, start_paused=True, clock=True))
    assert call_trigger(graph, "/player/step").success, "one message while paused: the latched plan"
    assert not ticks
    late = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    plan = graph.collect(String, "/plan", late)  # joins after the plan was published
    assert wait_until(lambda: bool(plan), 10) and plan[0].data == "the plan", "transient_local reaches late joiners"
    assert call_trigger(graph, "/player/step").success
    assert wait_until(lambda: len(ticks) == 1, 5) and ticks[0].data == "0"
    assert call_trigger(graph, "/player/resume").success
    assert wait_until(lambda: len(ticks) == 50, 10)
    assert [t.data for t in ticks] == [str(k) for k in range(50)]
    stamps = [cv.seconds_from_stamp(c.clock) for c in clock]
    assert stamps and 5.0 <= min(stamps) and max(stamps) <= 6.01, "/clock carries the bag's time"
    assert all(b >= a for a, b in itertools.pairwise(stamps))


def test_player_plays_real_mcap_bags_including_a_split_one(graph: Graph, realbag: Callable[[str], Path]) -> None:
    got: list[bytes] = []
    graph.node.create_subscription(String, "/topic", lambda d: got.append(bytes(d)), 100, raw=True)
    proc = graph.start(player(realbag("mcap_talker"), rate=10.0, topics="/topic", wait_for_subscribers=1))
    assert ended(proc, 30) == 0
    assert got == [bytes(d) for _, _, d in messages(realbag("mcap_talker"), ["/topic"])]
    aaa: list[bytes] = []
    graph.node.create_subscription(String, "AAA", lambda d: aaa.append(bytes(d)), 1000, raw=True)
    proc = graph.start(player(realbag("mcap_wbag"), topics="AAA", wait_for_subscribers=1))
    assert ended(proc, 30) == 0, "five files, one metadata.yaml"
    assert "played 804 messages" in proc.log_path.read_text(), "every message of the five files"
    # All 804 were recorded within 2 µs and go out in one burst: how many a loaded machine's
    # subscriber takes in varies; the bytes are checked above on the talker.
    assert wait_until(lambda: len(aaa) >= 100, 10), f"{len(aaa)} of 804 received"


def test_player_remaps_offsets_and_loops(graph: Graph, realbag: Callable[[str], Path]) -> None:
    got: list[str] = []
    graph.node.create_subscription(String, "/chatter", lambda m: got.append(m.data), 100)
    bag = realbag("sqlite3_talker")
    words = [decode(c, d).data for c, _, d in messages(bag, ["/topic"])]
    proc = graph.start(player(bag, topics="/topic", remap="/topic:=/chatter", rate=10.0, start_offset_s=2.0,
                              loop=True, wait_for_subscribers=1))
    assert wait_until(lambda: len(got) >= 12, 20), f"{got}"
    proc.send(signal.SIGINT)
    first = got[:len(got)]
    assert first[0] == words[4], "2 s into a 2 Hz bag: the fifth message first"
    assert words[-1] in first and first[first.index(words[-1]) + 1] == words[4], "then again from the offset"


def short_bag(path: Path, n: int = 20) -> list[str]:
    """``n`` String messages on /replay, 10 ms apart (0.19 s of bag)."""
    s = typestore()
    w = BagWriter(path)
    w.add("/replay", "std_msgs/msg/String")
    for k in range(n):
        data = bytes(s.serialize_cdr(s.types["std_msgs/msg/String"](data=f"m{k}"), "std_msgs/msg/String"))
        w.write("/replay", 10**9 + k * 10_000_000, data)
    w.close()
    return [f"m{k}" for k in range(n)]


@pytest.mark.parametrize("clock", [False, True])
def test_a_running_subscriber_gets_all_of_a_short_replay_every_time(graph: Graph, tmp_path: Path,
                                                                     clock: bool) -> None:
    """20 fresh players, 10 at a time (a loaded start), each with the default wait only: the
    subscribers that were already running receive every message from the first."""
    sent = short_bag(tmp_path / "bag")
    got: dict[int, list[str]] = {k: [] for k in range(20)}
    for k in range(20):
        graph.node.create_subscription(String, f"/replay_{k}", lambda m, k=k: got[k].append(m.data), 100)
    ticks = graph.collect(Clock, "/clock", 100) if clock else []
    for batch in range(2):
        procs = [graph.start(NodeSpec(name=f"player_{k}", package="pliant_bag", executable="player",
                                      parameters={"bag": str(tmp_path / "bag"), "remap": f"/replay:=/replay_{k}",
                                                  "clock": clock}))
                 for k in range(batch * 10, batch * 10 + 10)]
        for p in procs:
            assert ended(p, 60) == 0, p.log_path.read_text()[-2000:]
    wait_until(lambda: all(len(v) == len(sent) for v in got.values()), 10)
    # (the players' logs say when each started and what had matched)
    short = {k: len(v) for k, v in got.items() if v != sent}
    assert not short, f"replays that missed messages (received of {len(sent)}): {short}"
    if clock:
        assert ticks, "/clock reached its subscriber"


# Per real bag: what the player can play here (installed types), or why it refuses.
REAL_PLAYS = {"sqlite3_talker": 20, "mcap_talker": 20, "mcap_wbag": 6074, "sqlite3_empty": "hold no message",
              "mcap_cdr_test": "no topic to play", "mcap_service_events": "no topic to play",
              "sqlite3_service_events": "no topic to play",
              "mcap_reindex_no_metadata/multiple_files_0.mcap": 1324}


def test_every_real_bag_plays_or_is_refused_by_name(graph: Graph, realbags: Path) -> None:
    procs = {name: graph.start(NodeSpec(name=f"player_{k}", package="pliant_bag", executable="player",
                                        parameters={"bag": str(realbags / name), "rate": 20.0,
                                                    "remap": ",".join(f"{t}:=/real_{k}{t}" for t in
                                                                      ("/topic", "/rosout", "/chatter")),
                                                    "discovery_s": 0.0}))
             for k, name in enumerate(REAL_PLAYS)}
    for name, proc in procs.items():
        want = REAL_PLAYS[name]
        code = ended(proc, 120)
        log = proc.log_path.read_text()
        if isinstance(want, int):
            assert code == 0 and f"played {want} messages" in log, f"{name}: {log[-1500:]}"
        else:
            assert code == 2 and want in log, f"{name}: {log[-1500:]}"
            if "service" in name or "cdr" in name:
                assert "test_msgs/" in log, "the skipped types are named"
