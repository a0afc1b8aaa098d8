"""The live view through real DDS and a real WebSocket: ``scripts/pliant run --foxglove`` with
a Foxglove-protocol client connected during the run — schemas, raw CDR that decodes to what
the graph published, sim time, a late topic, the task's markers, and hostile clients that
must not disturb the run."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from fox_client import FoxClient, open_socket
from geometry_msgs.msg import PolygonStamped
from std_msgs.msg import Float64, String

from pliant_bag.types import typestore
from pliant_core.contract import load_contract
from pliant_orchestrator.scenario import project_root
from pliant_orchestrator.testing import Graph, contract_qos, run_pliant, wait_until

pytestmark = pytest.mark.graph

LATE = "/live_view_test/late"


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def hostile_clients(url: str) -> dict[str, object]:
    """Garbage, unknown channels, 20 clients at once that vanish mid-stream, and one that
    subscribes to everything and never reads. Returns what the server answered."""
    bad = FoxClient(url)
    assert bad.wait(lambda: bool(bad.channels), 15)
    bad.send("{this is not json")
    bad.send(json.dumps({"op": "subscribe", "subscriptions": [{"id": 1, "channelId": 987654}]}))
    bad.send(json.dumps({"op": "no_such_op"}))
    bad.send(b"\x07\x00\x01garbage")
    bad.wait(lambda: len(bad.status) >= 2 or bad.closed, 10)
    answered = {"status": list(bad.status), "closed": bad.closed}
    bad.close()

    crowd: list[FoxClient] = []
    lock = threading.Lock()

    def join() -> None:
        c = FoxClient(url)
        with lock:
            crowd.append(c)

    threads = [threading.Thread(target=join) for _ in range(20)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=30)
    assert len(crowd) == 20, f"only {len(crowd)} of 20 simultaneous clients connected"
    for c in crowd:
        assert c.wait(lambda c=c: bool(c.channels), 15)
        c.subscribe(*c.topics())
    assert all(c.wait(lambda c=c: sum(map(len, c.messages.values())) > 0, 20) for c in crowd), "a client got nothing"
    for c in crowd:  # gone mid-stream, without a closing handshake
        c.ws.socket.close()

    slow = open_socket(url)  # never reads: the server's queue for it fills
    adverts = []
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline and len(adverts) < 5:
        frame = slow.recv(timeout=2)
        if isinstance(frame, str) and json.loads(frame)["op"] == "advertise":
            adverts.extend(json.loads(frame)["channels"])
    slow.send(json.dumps({"op": "subscribe", "subscriptions": [{"id": i + 1, "channelId": c["id"]}
                                                                for i, c in enumerate(adverts)]}))
    answered["slow"] = slow
    return answered


def state(proc: subprocess.Popen[str], client: FoxClient, run_dir: Path, since: float) -> str:
    """What a failed wait saw: the run's and the client's state, and the bridge's last lines."""
    log = run_dir / "logs" / "foxglove_bridge.log"
    lines = log.read_text(encoding="utf-8", errors="replace").splitlines()[-15:] if log.exists() else ["(no log)"]
    return (f"after {time.monotonic() - since:.1f} s; run exit code {proc.poll()}; client closed {client.closed}; "
            f"channels {sorted(client.topics())}\nbridge log:\n" + "\n".join(lines))


def test_a_foxglove_client_watches_a_real_run(graph: Graph, tmp_path: Path) -> None:
    port = free_port()
    url = f"ws://127.0.0.1:{port}"
    run_dir = tmp_path / "run"
    rms = graph.collect(Float64, "/shape/rms_error", contract_qos("shape_rms_error"))
    outlines = graph.collect(PolygonStamped, "/object/boundary", contract_qos("object_boundary"))
    # backlog 200: small, so that the client that never reads fills its queue within the run,
    # but 10 s of time messages (20 Hz), which a client's queue must hold: at backlog 16 this
    # test's own client was disconnected by the server after a 0.8 s stall of its reader (in 2
    # of 6 full suites; "client closed" then ended the wait for the late topic at once).
    cmd = [sys.executable, "-m", "pliant_orchestrator.cli", "run", "shape_ellipse", "--domain-id",
           str(graph.domain_id), "--run-dir", str(run_dir), "--quiet", "--foxglove", str(port),
           "--set", "shape_planner.task_duration_s=15", "--set", "foxglove_bridge.backlog=200"]
    proc = subprocess.Popen(cmd, cwd=project_root(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    slow = None
    try:
        client = FoxClient(url)
        contract = load_contract()
        shown = {"object_boundary", "finger_state", "finger_command", "shape_desired_contacts", "shape_rms_error",
                 "clock", "viz_markers", "sim_status", "run_metrics"}
        names = {"/" + contract.topic(t).name.lstrip("/"): contract.topic(t).type for t in shown}
        assert client.wait(lambda: set(names) <= set(client.topics()), 90), (
            f"not advertised: {set(names) - set(client.topics())}")
        assert "time" in client.server_info["capabilities"]
        store = typestore()
        for name, msgtype in names.items():
            c = client.topics()[name]
            assert (c["encoding"], c["schemaEncoding"], c["schemaName"]) == ("cdr", "ros2msg", msgtype)
            assert c["schema"] == store.generate_msgdef(msgtype, ros_version=2)[0]  # with its dependencies
        client.subscribe("/shape/rms_error", "/object/boundary", "/viz/markers")

        answered = hostile_clients(url)
        slow = answered["slow"]
        assert answered["status"] or answered["closed"], "garbage got neither a protocol error nor a drop"
        assert any("987654" in s["message"] or "nknown channel" in s["message"]
                   for s in answered["status"]), answered["status"]  # type: ignore[union-attr]

        late = graph.publisher(String, LATE, 10)
        t_late = time.monotonic()
        assert client.wait(lambda: LATE in client.topics(), 20), (
            "a topic that appeared later was not advertised: " + state(proc, client, run_dir, t_late))
        assert client.topics()[LATE]["schemaName"] == "std_msgs/msg/String"
        client.subscribe(LATE)
        sent = 0
        while client.count(LATE) < 3 and sent < 200:
            late.publish(String(data=f"late {sent}"))
            sent += 1
            time.sleep(0.05)
        assert client.count(LATE) >= 3
        with graph.lock:
            graph.node.destroy_publisher(late)
        t_gone = time.monotonic()
        assert client.wait(lambda: LATE in client.unadvertised, 20), (
            "a vanished topic was not unadvertised: " + state(proc, client, run_dir, t_gone))

        assert client.wait(lambda: client.count("/viz/markers") >= 5 and client.count("/shape/rms_error") >= 20, 60)
        out, _ = proc.communicate(timeout=600)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
        if slow is not None:
            slow.close()  # type: ignore[attr-defined]
    client.close()
    assert proc.returncode == 0, out[-4000:]

    # The relayed bytes are the graph's own: they decode to values the graph published.
    published = {m.data for m in rms}
    relayed = [store.deserialize_cdr(d, "std_msgs/msg/Float64").data for _, d in client.messages["/shape/rms_error"]]
    # The planner's first values can reach the bridge before this test's own subscriber has
    # matched the planner: under load discovery completes in any order, and a volatile topic
    # does not resend them. A suite with five busy loops beside it relayed four such values
    # (the initial error) first. From the first value both have on, every relayed one must be
    # the graph's own.
    first = next((i for i, v in enumerate(relayed) if v in published), None)
    assert first is not None and len(relayed) - first >= 20, (
        f"first relayed value this test's listener also got: {first}, of {len(relayed)} relayed; the listener got "
        f"{len(rms)}")
    assert all(v in published for v in relayed[first:]), "a relayed rms_error was never published"
    by_stamp = {(m.header.stamp.sec, m.header.stamp.nanosec): m for m in outlines}
    matched = 0
    for _, d in client.messages["/object/boundary"]:
        m = store.deserialize_cdr(d, "geometry_msgs/msg/PolygonStamped")
        mine = by_stamp.get((m.header.stamp.sec, m.header.stamp.nanosec))
        if mine is not None:
            matched += 1
            assert [(p.x, p.y) for p in m.polygon.points] == [(p.x, p.y) for p in mine.polygon.points]
    assert matched >= 10
    late_values = [store.deserialize_cdr(d, "std_msgs/msg/String").data for _, d in client.messages[LATE]]
    assert all(v.startswith("late ") for v in late_values)

    # Sim time drives the server's time, and the messages are stamped with it.
    assert len(client.times) >= 20 and client.times == sorted(client.times)
    assert 1e9 <= client.times[-1] <= 60e9, client.times[-1]  # ns of sim time, not wall time since 1970

    # The task drawn: the object, the desired curve and contacts, 36 fingers and their force arrows.
    last = store.deserialize_cdr(client.messages["/viz/markers"][-1][1], "visualization_msgs/msg/MarkerArray")
    by_ns: dict[str, int] = {}
    for m in last.markers:
        by_ns[m.ns] = by_ns.get(m.ns, 0) + 1
    assert {"object", "desired_shape", "desired_contacts", "fingers"} <= set(by_ns), by_ns
    assert by_ns.get("finger_forces") == 36

    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["ok"], summary
    assert summary["metrics"]["foxglove_relayed"] > 0
    assert summary["metrics"]["foxglove_outbox_full"] >= 1, "the slow client's queue never filled"
    for log in ("foxglove_bridge", "task_markers"):
        text = (run_dir / "logs" / f"{log}.log").read_text()
        assert "Traceback" not in text, text[-3000:]
    assert wait_until(lambda: not graph.node.count_publishers("/viz/markers"), 10)


def test_a_port_in_use_is_refused_before_anything_starts(tmp_path: Path) -> None:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        res = run_pliant(["run", "--foxglove", str(port), "--run-dir", str(tmp_path / "run")], timeout=120)
    assert res.returncode == 2, res.stdout + res.stderr
    assert f"cannot listen on 127.0.0.1:{port}" in res.stderr and "choose another port" in res.stderr
    assert not (tmp_path / "run" / "logs").exists()


# The shape task is drawn in the run above; the target point's scene is checked in the core tests
# (its graph run would add 25 s to the suite for the same node code).
@pytest.mark.parametrize(("scenario", "namespaces"), [
    ("needle_insertion", {"tip_truth", "tip_measured", "tip_estimate", "path_truth", "path_estimate",
                          "needle_target", "estimate_covariance"}),
])
def test_each_task_is_drawn_with_its_values(graph: Graph, tmp_path: Path, scenario: str,
                                            namespaces: set[str]) -> None:
    port = free_port()
    run_dir = tmp_path / "run"
    cmd = [sys.executable, "-m", "pliant_orchestrator.cli", "run", scenario, "--domain-id", str(graph.domain_id),
           "--run-dir", str(run_dir), "--quiet", "--foxglove", str(port)]
    proc = subprocess.Popen(cmd, cwd=project_root(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        client = FoxClient(f"ws://127.0.0.1:{port}")
        wanted = ("/viz/markers", "/viz/task_values")
        assert client.wait(lambda: set(wanted) <= set(client.topics()), 90), sorted(client.topics())
        client.subscribe(*wanted)
        out, _ = proc.communicate(timeout=600)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    client.close()
    assert proc.returncode == 0, out[-4000:]
    store = typestore()
    seen: set[str] = set()
    for _, d in client.messages["/viz/markers"]:
        seen |= {m.ns for m in store.deserialize_cdr(d, "visualization_msgs/msg/MarkerArray").markers}
    assert namespaces <= seen, namespaces - seen
    values = [store.deserialize_cdr(d, "std_msgs/msg/Float64MultiArray")
              for _, d in client.messages["/viz/task_values"]]
    names = values[-1].layout.dim[0].label.split(",")
    series = {n: [float(v.data[i]) for v in values] for i, n in enumerate(names)}
    summary = json.loads((run_dir / "summary.json").read_text())
    if scenario == "target_point":
        final = summary["metrics"]["target_error_final_m"]
        last = series["target_to_goal_m"][-1]
        assert last == pytest.approx(final, abs=2e-4), (series["target_to_goal_m"][-5:], final)
        assert max(v for v in series["target_to_goal_m"] if v == v) > 5e-3  # it started well away from the goal
    else:
        done = [v for v in series["estimate_to_target_m"] if v == v]
        assert done[-1] < 2e-3 < done[0], (done[0], done[-1])  # the needle went to the target
        nees = np.array([v for v in series["nees"] if v == v])
        assert len(nees) > 20 and 0.5 < float(np.median(nees)) < 30, np.percentile(nees, [5, 50, 95])


def test_bag_play_with_foxglove_relays_the_bags_bytes_and_draws_its_task(graph: Graph, tmp_path: Path) -> None:
    """A bag a Pliant run recorded (custom data pliant.scenario), played with --foxglove: the
    client gets the bag's own bytes, and the task's markers drawn from them."""
    from pliant_bag.writer import BagWriter

    store = typestore()
    poly_t, point_t = store.types["geometry_msgs/msg/PolygonStamped"], store.types["geometry_msgs/msg/Point32"]
    header_t, time_t = store.types["std_msgs/msg/Header"], store.types["builtin_interfaces/msg/Time"]
    bag = tmp_path / "bag"
    w = BagWriter(bag, custom={"pliant.scenario": "shape_ellipse"})
    w.add("/object/boundary", "geometry_msgs/msg/PolygonStamped")
    sent = []
    for k in range(120):  # 6 s at 20 Hz
        ring = [point_t(x=0.05 * np.cos(a), y=0.05 * np.sin(a) * (1 + 0.001 * k), z=0.0)
                for a in np.linspace(0, 2 * np.pi, 36, endpoint=False)]
        msg = poly_t(header=header_t(stamp=time_t(sec=k, nanosec=0), frame_id="world"), polygon=store.types[
            "geometry_msgs/msg/Polygon"](points=ring))
        data = bytes(store.serialize_cdr(msg, "geometry_msgs/msg/PolygonStamped"))
        sent.append(data)
        w.write("/object/boundary", 10**9 + k * 50_000_000, data)
    w.close()

    port = free_port()
    # Played once the boundary has its two subscribers (task_markers, and the bridge for the client):
    # a fixed delay once let a loaded machine start the markers node too late to draw anything.
    proc = subprocess.Popen([sys.executable, "-m", "pliant_orchestrator.cli", "bag", "play", str(bag), "--foxglove",
                             str(port), "--delay", "1", "--wait-for-subscribers", "2", "--wait-timeout", "90"],
                            cwd=project_root(), stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, env={**os.environ,
                                                                       "ROS_DOMAIN_ID": str(graph.domain_id)})
    try:
        client = FoxClient(f"ws://127.0.0.1:{port}")
        assert client.wait(lambda: {"/object/boundary", "/viz/markers"} <= set(client.topics()), 30), (
            sorted(client.topics()))
        client.subscribe("/object/boundary", "/viz/markers")
        out, _ = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    client.close()
    assert proc.returncode == 0, out[-3000:]
    relayed = [d for _, d in client.messages.get("/object/boundary", [])]
    assert len(relayed) >= 40 and all(d in sent for d in relayed), "relayed bytes differ from the bag's"
    assert client.messages.get("/viz/markers"), (
        f"no markers relayed (subscribed again: {client.resubscribed}); bag play said:\n{out[-3000:]}")
    markers = [store.deserialize_cdr(d, "visualization_msgs/msg/MarkerArray")
               for _, d in client.messages["/viz/markers"]]
    assert any(m.ns == "object" and len(m.points) == 37 for a in markers for m in a.markers)
    assert any(m.ns == "desired_shape" for a in markers for m in a.markers)  # the scenario's desired ellipse
