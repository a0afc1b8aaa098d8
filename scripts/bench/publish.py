"""What one ``Publisher.publish`` of a finger command costs (``scripts/pliant bench publish``).

A finger command as the controllers send it (a 2-joint ``sensor_msgs/JointState`` from their
``FingerCommandWriter``, published raw, reliable, depth 100 like ``fingers/command``), to 0,
1 or 2 reader processes (each on the EventsExecutor, reading raw), measured side by side in
one run:

- ``100 Hz``: one publish per 10 ms, the publisher asleep in between, as a finger node
  answering a 100 Hz state is;
- ``100 Hz x9``: nine publishes back to back per 10 ms, as a container of nine finger nodes
  answers one state (``first`` = the first of the nine, ``rest`` = the mean of the others);
- ``100 Hz 9 pubs``: the same nine, each from its own node's writer (nine nodes of one
  process), as the container's nodes publish: what one writer shared among them would save;
- ``100 Hz awake``: one publish per 10 ms, the publisher busy-waiting in between (awake, its
  caches its own): what of the ``100 Hz`` cost is waking up;
- ``1 kHz``: one publish per millisecond.

Each publish's CPU time is the publishing thread's (``time.thread_time``): rclpy, rmw and
Fast DDS, with the writer's hand-over to the readers' transport. Prints a table, the ratio of
each case to ``1 kHz`` with the same readers, and, last, one JSON line. A node's per-answer
cost in a graph run is its callback plus at least this; what is left over is the executor's
wake-up and take.

Options: ``--samples N`` (per case at 100 Hz, default 500; 1 kHz takes 4 N).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from typing import Any

import numpy as np
from _procs import stop_processes

READER = """
import sys, rclpy
from rclpy.node import Node
from rclpy.experimental import EventsExecutor
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
rclpy.init(domain_id=int(sys.argv[1]))
node = Node("bench_publish_reader")
node.create_subscription(JointState, "/bench/command", lambda raw: None,
                         QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE), raw=True)
ex = EventsExecutor()
ex.add_node(node)
try:
    while rclpy.ok():
        ex.spin_once(timeout_sec=0.1)
except Exception:  # terminated by the benchmark: the context is shut down under the loop
    pass
ex.shutdown()  # torn down before exit (see bench loop's echo: Fast DDS spun at exit otherwise)
node.destroy_node()
rclpy.try_shutdown()
"""

CASES = [("100 Hz", 0.01, 1, False, 1), ("100 Hz x9", 0.01, 9, False, 1),
         ("100 Hz 9 pubs", 0.01, 9, False, 9), ("100 Hz awake", 0.01, 1, True, 1), ("1 kHz", 0.001, 1, False, 1)]


def measure(pubs: list[Any], raw: bytes, period_s: float, burst: int, n: int, awake: bool = False) -> dict[str, float]:
    """Mean CPU and wall time per publish (s), and of a burst's first and other publishes."""
    first: list[float] = []
    rest: list[float] = []
    wall = 0.0
    next_t = time.perf_counter() + period_s
    for _ in range(n):
        if awake:
            while time.perf_counter() < next_t:
                pass
        elif next_t > time.perf_counter():
            time.sleep(next_t - time.perf_counter())  # asleep between periods, as a node waiting on its executor
        next_t += period_s
        for j in range(burst):
            w0, c0 = time.perf_counter(), time.thread_time()
            pubs[j % len(pubs)].publish(raw)
            c1, w1 = time.thread_time(), time.perf_counter()
            (first if j == 0 else rest).append(c1 - c0)
            wall += w1 - w0
    every = first + rest
    return {"cpu_s": sum(every) / len(every), "wall_s": wall / len(every), "first_cpu_s": sum(first) / len(first),
            "rest_cpu_s": sum(rest) / len(rest) if rest else float("nan")}


def run_case(domain: int, readers: int, samples: int) -> dict[str, dict[str, float]]:
    import rclpy
    from rclpy.node import Node
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState

    from pliant_nodes.conversions import FingerCommandWriter, RawStamp

    env = {**os.environ, "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    procs = [subprocess.Popen([sys.executable, "-c", READER, str(domain)], env=env) for _ in range(readers)]
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=domain, args=[])
    out: dict[str, dict[str, float]] = {}
    try:
        node = Node("bench_publish", context=ctx)
        qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
        # Nine nodes of one process (one DDS participant), each with its own writer, as a
        # container of nine finger controllers is; the cases of one writer use the first.
        nodes = [node] + [Node(f"bench_publish_{k}", context=ctx) for k in range(1, 9)]
        pubs = [n.create_publisher(JointState, "/bench/command", qos) for n in nodes]
        raw = FingerCommandWriter([3], "force", "world").serialize(RawStamp(1, 0), np.array([[0.5, -0.25]]))
        deadline = time.monotonic() + 20.0
        while min(p.get_subscription_count() for p in pubs) < readers:
            if time.monotonic() > deadline:
                raise RuntimeError(f"the {readers} reader processes were not discovered within 20 s")
            time.sleep(0.05)
        time.sleep(1.0)  # reliable matching settles
        for label, period_s, burst, awake, writers in CASES:
            n = samples * 4 if period_s < 0.005 else samples
            out[label] = measure(pubs[:writers], raw, period_s, burst, n, awake)
        for n_ in nodes:
            n_.destroy_node()
    finally:
        rclpy.try_shutdown(context=ctx)
        for pid in stop_processes(procs):
            print(f"  (reader process {pid} did not exit on SIGTERM within 10 s: killed)", flush=True)
    return out


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(prog="pliant bench publish", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--samples", type=int, default=500, help="periods per case at 100 Hz (default 500)")
    args = ap.parse_args(argv)
    if args.samples < 10:
        ap.error(f"--samples must be at least 10, got {args.samples}")
    base = 60 + (os.getpid() % 10)  # a domain id per run of this benchmark
    results: dict[int, dict[str, dict[str, float]]] = {}
    for k, readers in enumerate((0, 1, 2)):
        print(f"[{k + 1}/3] {readers} reader process(es) ...", flush=True)
        results[readers] = run_case(base + k, readers, args.samples)
    print()
    print(f"{'readers':>7} {'case':<12} {'cpu us':>7} {'wall us':>8} {'first us':>8} {'rest us':>8} {'x 1 kHz':>7}")
    for readers, cases in results.items():
        ref = cases["1 kHz"]["cpu_s"]
        for label, r in cases.items():
            rest = "" if r["rest_cpu_s"] != r["rest_cpu_s"] else f"{r['rest_cpu_s'] * 1e6:.1f}"
            print(f"{readers:>7} {label:<12} {r['cpu_s'] * 1e6:>7.1f} {r['wall_s'] * 1e6:>8.1f} "
                  f"{r['first_cpu_s'] * 1e6:>8.1f} {rest:>8} {r['cpu_s'] / ref:>7.2f}")
    print("cpu = the publishing thread's CPU per publish; first / rest = the first publish of each period and "
          "the others of a burst; x 1 kHz = cpu over the same readers' cpu at 1 kHz")
    print(json.dumps({"publish_cpu_s": {str(n): {label: round(r["cpu_s"], 9) for label, r in c.items()}
                                        for n, c in results.items()},
                      "burst_first_rest_cpu_s": {str(n): [round(c["100 Hz x9"]["first_cpu_s"], 9),
                                                          round(c["100 Hz x9"]["rest_cpu_s"], 9)]
                                                 for n, c in results.items()}}))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
