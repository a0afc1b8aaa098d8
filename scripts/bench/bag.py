"""Bag benchmarks (``scripts/pliant bench bag``), measured side by side in one run.

1. Recorder: the highest sustained rate of PoseArray(127) messages (the simulator's
   ``object/nodes``, 7.1 kB) it records without loss, 4 s per rate, publisher in this
   process (raw bytes, reliable), recorder as its own process; and the ratio of that rate to
   the default scenario's full rate (all its topics, measured from a recorded run).
2. Recorder CPU per message, taking one message per executor wait (``take_batch`` 0, as
   rclpy's executor does) vs what is queued (``take_batch`` 200, the default): the same
   PoseArray stream at 2,000 Hz for 4 s, recorder process CPU time (user + system) per
   message recorded, side by side.
3. Player: timing error of 3,000 messages at 500 Hz (actual − intended publish time, as
   received by a subscriber in this process): median, p99, max.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import rclpy
from geometry_msgs.msg import Pose, PoseArray
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.serialization import serialize_message
from std_msgs.msg import String

from pliant_bag.info import info
from pliant_bag.reindex import reindex
from pliant_bag.types import typestore
from pliant_bag.writer import BagWriter

ROOT = Path(__file__).resolve().parents[2]
DOMAIN = "77"
RATES = (1000, 2000, 4000, 8000)


def pliant(*args: str, **kw: object) -> subprocess.Popen[bytes]:
    env = {**os.environ, "ROS_DOMAIN_ID": DOMAIN, "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    return subprocess.Popen([sys.executable, "-m", "pliant_orchestrator.cli", *args], cwd=ROOT, env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, **kw)  # type: ignore[call-overload]


def stream(node: rclpy.node.Node, pub: Any, topic: str, data: bytes, rate: int, seconds: float = 4.0) -> int:
    """Once a subscriber is there (and 0.5 s more), publish ``data`` at ``rate`` Hz (busy-wait
    pacing) for ``seconds``, then wait 1 s; returns the count sent."""
    t0 = time.monotonic()
    while node.count_subscribers(topic) < 1 and time.monotonic() - t0 < 20:
        time.sleep(0.05)
    time.sleep(0.5)
    sent, start, period = 0, time.perf_counter(), 1.0 / rate
    while time.perf_counter() - start < seconds:
        due = start + sent * period
        while time.perf_counter() < due:
            pass
        pub.publish(data)
        sent += 1
    time.sleep(1.0)
    return sent


def recorder_rate(node: rclpy.node.Node, rate: int, out: Path) -> tuple[int, int]:
    msg = PoseArray(poses=[Pose() for _ in range(127)])
    data = serialize_message(msg)
    qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
    pub = node.create_publisher(PoseArray, "/bench/nodes", qos)
    rec = pliant("bag", "record", "/bench/nodes", "-o", str(out))
    sent = stream(node, pub, "/bench/nodes", data, rate)
    rec.send_signal(signal.SIGINT)
    try:
        rec.wait(timeout=90)
    except subprocess.TimeoutExpired:
        rec.kill()
        print(f"  (the recorder did not stop within 90 s of SIGINT at {rate} Hz)")
    node.destroy_publisher(pub)
    if not (out / "metadata.yaml").exists():
        reindex(out)
    got = sum(t.count for t in info(out).topics)
    return sent, got


def recorder_cpu(node: rclpy.node.Node, take_batch: int, out: Path, rate: int = 2000) -> tuple[int, int, float]:
    """(sent, recorded, recorder CPU s) for ``rate`` Hz of PoseArray over 4 s."""
    data = serialize_message(PoseArray(poses=[Pose() for _ in range(127)]))
    pub = node.create_publisher(PoseArray, "/bench/cpu", QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE))
    env = {**os.environ, "ROS_DOMAIN_ID": DOMAIN, "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    rec = subprocess.Popen([sys.executable, "-m", "pliant_orchestrator.entry", "pliant_bag.recorder:main", "--ros-args",
                            "-p", "topics:=/bench/cpu", "-p", f"output:={out}", "-p", f"take_batch:={take_batch}"],
                           cwd=ROOT, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    sent = stream(node, pub, "/bench/cpu", data, rate)
    rec.send_signal(signal.SIGINT)
    rec.wait(timeout=90)
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    node.destroy_publisher(pub)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return sent, sum(t.count for t in info(out).topics), cpu


def player_timing(node: rclpy.node.Node, tmp: Path) -> np.ndarray:
    store = typestore()
    bag = tmp / "timing"
    w = BagWriter(bag)
    w.add("/bench/tick", "std_msgs/msg/String")
    for k in range(3000):
        w.write("/bench/tick", 10**9 + k * 2_000_000,
                bytes(store.serialize_cdr(store.types["std_msgs/msg/String"](data=str(k)), "std_msgs/msg/String")))
    w.close()
    arrivals: list[tuple[int, int]] = []
    node.create_subscription(String, "/bench/tick", lambda m: arrivals.append((int(m.data), time.perf_counter_ns())),
                             QoSProfile(depth=1000))
    play = pliant("bag", "play", str(bag))
    play.wait(timeout=60)
    time.sleep(0.5)
    k = np.array([a for a, _ in arrivals])
    t = np.array([b for _, b in arrivals], dtype=float)
    intended = (k - k[0]) * 2e6
    err = (t - t[0]) - intended
    return np.asarray(err - np.min(err)) * 1e-6  # ms, relative to the earliest (the first one's latency)


def pacing_baseline(n: int = 3000, period_s: float = 0.002) -> np.ndarray:
    """The same schedule kept by a bare Python thread (no ROS): what this machine allows."""
    late = np.empty(n)
    start = time.perf_counter()
    for k in range(n):
        due = start + k * period_s
        delay = due - time.perf_counter()
        if delay > 0:
            time.sleep(delay)
        late[k] = time.perf_counter() - due
    return late * 1e3


def main() -> None:
    argparse.ArgumentParser(prog="pliant bench bag", description=__doc__,
                            formatter_class=argparse.RawDescriptionHelpFormatter).parse_args()
    rclpy.init(domain_id=int(DOMAIN))
    node = rclpy.create_node("bag_bench")
    ex = SingleThreadedExecutor()
    ex.add_node(node)
    spinner = threading.Thread(target=ex.spin, daemon=True)
    spinner.start()
    tmp = Path(tempfile.mkdtemp(prefix="pliant-bag-bench-"))
    try:
        size = len(serialize_message(PoseArray(poses=[Pose() for _ in range(127)])))
        print(f"recorder, PoseArray(127) = {size / 1e3:.1f} kB, 4 s per rate:")
        best = 0
        for r in RATES:
            sent, got = recorder_rate(node, r, tmp / f"rec{r}")
            print(f"  {r:5d} Hz: sent {sent}, recorded {got} ({100 * got / sent:.2f} %)")
            if got == sent:
                best = r
        # The same process at 1 Hz: its start-up, discovery and teardown, taken off the others.
        _, _, idle = recorder_cpu(node, 200, tmp / "cpu_idle", rate=1)
        cpu = {}
        for batch in (0, 200):
            sent, got, used = recorder_cpu(node, batch, tmp / f"cpu{batch}")
            cpu[batch] = (used - idle) / max(got, 1)
            print(f"recorder take_batch {batch:3d}: sent {sent}, recorded {got}, CPU {used:.2f} s "
                  f"({idle:.2f} s of it idle at 1 Hz): {cpu[batch] * 1e6:.0f} µs per message")
        print(f"recorder CPU per message, take_batch 0 / 200 = {cpu[0] / max(cpu[200], 1e-12):.2f}")
        run_dir = tmp / "run"
        res = subprocess.run([sys.executable, "-m", "pliant_orchestrator.cli", "run", "shape_ellipse", "--record",
                              "--quiet", "--domain-id", DOMAIN, "--run-dir", str(run_dir), "--set",
                              "shape_planner.task_duration_s=5.0"], cwd=ROOT, capture_output=True, check=False)
        i = info(run_dir / "bag")
        full = i.messages / max(i.duration_s, 1e-9)
        nodes = next((t.rate_hz for t in i.topics if t.name == "/object/nodes"), 0.0)
        print(f"default scenario (shape_ellipse, exit {res.returncode}): {full:.0f} msg/s in all, "
              f"{nodes:.0f} msg/s of PoseArray")
        print(f"recorder without loss up to {best} Hz of PoseArray: {best / full:.1f}x the scenario's full rate "
              f"({best / max(nodes, 1e-9):.1f}x its PoseArray rate)")
        err = player_timing(node, tmp)
        base = pacing_baseline()
        print(f"player, 3000 messages at 500 Hz: timing error median {np.median(err):.3f} ms, "
              f"p99 {np.percentile(err, 99):.3f} ms, max {err.max():.3f} ms ({len(err)} received)")
        print(f"bare Python thread, same schedule: lateness median {np.median(base):.3f} ms, "
              f"p99 {np.percentile(base, 99):.3f} ms, max {base.max():.3f} ms; player p99 / baseline p99 = "
              f"{np.percentile(err, 99) / max(np.percentile(base, 99), 1e-6):.1f}")
        print(json.dumps({"recorder_lossless_hz": best, "scenario_full_rate_hz": round(full, 1),
                          "recorder_cpu_ratio_batch0_vs_200": round(cpu[0] / max(cpu[200], 1e-12), 2),
                          "player_p99_ms": round(float(np.percentile(err, 99)), 3)}))
    finally:
        ex.shutdown(timeout_sec=1.0)
        spinner.join(timeout=2.0)
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    main()
