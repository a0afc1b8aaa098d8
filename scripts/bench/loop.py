"""Closed-loop latency, real-time factor and CPU of the graph (``scripts/pliant bench loop``).

In one run on this machine, side by side:

1. the raw hop: a finger state as the loops carry it (a JointState of 36 fingers for the shape
   loops, of 3 for the target loops) echoed by a second process at the controllers' 100 Hz,
   raw bytes both ways and both processes on the EventsExecutor, one-way time = round trip /
   2, 1,000 samples; and the same fan-out as each loop without the nodes' work: as many echo
   processes as the loop has processes answering each state, each with as many echoing nodes
   as the loop's processes hold (a container's 9), reading it through one subscription per
   process as a container's nodes do (``ovh/fan``);
2. each closed loop as a real graph run (``pliant run``), free-running at 1.0x: the loop
   latency deformable_sim measures (wall time from publishing a finger state to receiving the
   command that answers it), the achieved real-time factor, the CPU of every process (the
   busiest in the table) and the orchestrator's, and what the row misses of its goals (the
   scenario's own expectations, and the three below) — each node on the executor it ships with (the EventsExecutor, the
   recorder aside) and, for two loops, every node on the SingleThreadedExecutor for
   comparison;
3. the ellipse at ``n_boundary`` 36, 72 and 144 (implicit integrator above 36), and the
   36-node decentralized ellipse with its delay-tolerant gains besides the default ones.

Prints a table and, last, one JSON line with the numbers. A row that fails, misses its
scenario's expectations, real time or its p99 goal keeps its run directory under
``./runs/bench-loop`` (the others are temporary). Goals: real time kept (the simulator's
achieved real-time factor at least ``RTF_GOAL``, 0.99), each loop's p99 at most two
control periods (0.02 s at 100 Hz), and each finger loop's node overhead (its p50 latency,
answered on arrival: no rate quantization) at most twice its two raw hops (``ovh/hops`` ≤ 2).
The needle loop's latency (tracker → EKF → controller) is what ``needle_controller``
measures from the stamps: capture of the pose behind each moving command's estimate to the
command (its period: 0.02 s at 50 Hz).
Options: ``--quick`` (skip the SingleThreadedExecutor comparison and the scaling runs),
``--only LABEL[,LABEL]`` (only those rows).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import struct
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from _procs import stop_processes

ROOT = Path(__file__).resolve().parents[2]
PERIOD_S = 0.01  # the finger controllers' control period (100 Hz)
PERIODS = {"needle_insertion": 0.02}  # needle_controller at 50 Hz
# Real time kept: the simulator's achieved real-time factor over the run at least this (a
# free-running simulator that falls behind is no longer the rig it stands in for).
RTF_GOAL = 0.99
# The raw hop carries a JointState of as many fingers as the loop's messages: every shape loop
# carries the object's 36 fingers' state; the target loops a point in and 1-3 fingers back.
HOP_FINGERS = 36
LOOP_FINGERS = {"target_point": 3, "target_point_passivity": 3}
# A finger loop's latency (wall time, measured by deformable_sim) holds its two DDS hops, state
# out and command back, each answered on arrival: no rate quantization. Its node overhead is
# compared with those two raw hops. The needle loop's latency is measured in sim time, which
# moves in /clock steps of 10 ms, so it cannot resolve an overhead of a few ms: not rated.
HOPS_PER_LOOP = 2
SHIPPED = "shipped"  # each node on the executor its class names (the loops' hot path on events)
UNRATED = ("needle_insertion",)
# shape_control.yaml's finger gains (the defaults), which shape_decentralized.yaml softens for
# the 36-node loop.
GAINS = ("kp", "kd", "ki", "rho", "epsilon")
DEFAULT_GAINS = {k: v for k, v in yaml.safe_load((ROOT / "config" / "params" / "shape_control.yaml").read_text())
                 ["/**"]["ros__parameters"].items() if k in GAINS}


def misses(r: dict[str, Any]) -> list[str]:
    """What a row misses of its goals: the scenario's own expectations (accuracy), real time
    (rtf ≥ RTF_GOAL, where the simulator reports it), p99 ≤ 2 control periods, node overhead
    ≤ 2x its raw hops (where rated)."""
    out = [] if r["goal"] == "met" else [r["goal"]]
    if slow(r):
        out.append(f"rtf {r['rtf']:.2f}")
    if late(r):
        out.append(f"p99 {r['p99_s'] / r['period_s']:.2f} periods")
    if r.get("overhead_ratio") is not None and r["overhead_ratio"] > 2.0:
        out.append(f"ovh {r['overhead_ratio']:.1f}x hops")
    return out


def overhead_ratio(r: dict[str, Any], scenario: str, hop_s: float) -> float | None:
    """A finger loop's node overhead over its raw hops: p50 latency / (2 × raw hop p50)."""
    if scenario in UNRATED or r.get("p50_s") is None or not hop_s:
        return None
    return float(r["p50_s"]) / (HOPS_PER_LOOP * hop_s)
ECHO = """
import sys, rclpy
from rclpy.node import Node
from rclpy.experimental import EventsExecutor
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
rclpy.init(domain_id=int(sys.argv[1]))
qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT)
ex = EventsExecutor()
# argv[3] nodes in this process, each with its own publisher, as a container's controllers
# have: each answers every message. They read it through one subscription, as a container's
# nodes share a topic they all read raw (pliant_nodes.runtime.InputShares).
nodes, pubs = [], []
for j in range(int(sys.argv[3])):
    node = Node(f"bench_echo_{j}")
    pubs.append(node.create_publisher(JointState, "/bench/back" + sys.argv[2], qos))
    ex.add_node(node)
    nodes.append(node)


def answer(raw):
    for pub in pubs:
        pub.publish(raw)


nodes[0].create_subscription(JointState, "/bench/out", answer, qos, raw=True)
try:
    while rclpy.ok():
        ex.spin_once(timeout_sec=0.1)
except Exception:  # terminated by the benchmark: the context is shut down under the loop
    pass
# Torn down before the interpreter exits: left to the exit handlers, Fast DDS's participant
# factory disabled the participant there and spun at 100 % of a core for good (a gdb stack:
# DomainParticipantFactory::~DomainParticipantFactory -> DomainParticipant::set_listener).
ex.shutdown()
for node in nodes:
    node.destroy_node()
rclpy.try_shutdown()
"""


def raw_hop(domain: int, n: int = 1000, echoers: int = 1, period_s: float = PERIOD_S,
            per_process: int = 1, fingers: int = HOP_FINGERS) -> dict[str, float]:
    """One-way latency of a finger state between two processes, s (half the round trip).

    The loops' own message and rate — a JointState of ``fingers`` fingers at the controllers'
    100 Hz — and both ends as lean as rclpy goes: raw bytes out and back, the stamp read from
    the bytes, each process on the EventsExecutor. (Measured here: 200 Hz instead of 100 takes
    0.1-0.2 ms off a hop, rclpy's conversion and the SingleThreadedExecutor in the measuring
    process add about as much, 36 fingers instead of 6 0.03-0.1 ms.)

    With ``echoers`` > 1, that many processes echo each message, as that many controller
    processes answer each finger state, and with ``per_process`` > 1 each of them holds that
    many echoing nodes, as a container does, all fed by one subscription as a container's raw
    readers of one topic are: every reply is a sample.
    """
    import rclpy
    from rclpy.experimental import EventsExecutor
    from rclpy.node import Node
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState

    from pliant_core.pacing import LoopLatency
    from pliant_nodes.conversions import FingerStateWriter, RawStamp, _find_once

    env = {**os.environ, "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    echoes = [subprocess.Popen([sys.executable, "-c", ECHO, str(domain), str(i), str(per_process)], env=env)
              for i in range(echoers)]
    replies = echoers * per_process
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=domain, args=[])
    node = Node("bench_hop", context=ctx)
    qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT)
    pub = node.create_publisher(JointState, "/bench/out", qos)
    sent: dict[int, float] = {}
    answers: dict[int, int] = {}
    rtt: list[float] = []
    # The simulator's own finger state (its writer), the sequence number in the stamp's
    # nanoseconds, found in the serialized message rather than assumed.
    writer = FingerStateWriter(range(fingers), "world")
    zeros = np.zeros((fingers, 2))
    marked = writer.serialize(RawStamp(0x1A2B3C4D, 0x0A1B2C3D), zeros, zeros, zeros)
    order = "<" if marked[1] == 1 else ">"
    at = _find_once(marked, struct.pack(f"{order}iI", 0x1A2B3C4D, 0x0A1B2C3D), "stamp") + 4

    def back(raw: bytes) -> None:
        k = struct.unpack_from(f"{order}I", raw, at)[0]
        t0 = sent.get(k)
        if t0 is None:
            return
        rtt.append(time.perf_counter() - t0)
        answers[k] = answers.get(k, 0) + 1
        if answers[k] == replies:
            del sent[k], answers[k]

    for i in range(echoers):
        node.create_subscription(JointState, f"/bench/back{i}", back, qos, raw=True)
    ex = EventsExecutor(context=ctx)
    ex.add_node(node)
    try:
        deadline = time.monotonic() + 20.0
        while pub.get_subscription_count() < echoers or \
                any(node.count_publishers(f"/bench/back{i}") < per_process for i in range(echoers)):
            ex.spin_once(timeout_sec=0.05)
            if time.monotonic() > deadline:
                raise RuntimeError("the echo processes were not discovered within 20 s")
        k = 0
        next_t = time.perf_counter()
        while len(rtt) < n * replies and k < 2 * n:
            if time.perf_counter() >= next_t:
                msg = writer.serialize(RawStamp(0, k), zeros, zeros, zeros)
                sent[k] = time.perf_counter()
                pub.publish(msg)
                k += 1
                next_t += period_s
            ex.spin_once(timeout_sec=max(0.0, next_t - time.perf_counter()))
    finally:
        ex.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)
        for pid in stop_processes(echoes):
            print(f"  (echo process {pid} did not exit on SIGTERM within 10 s: killed)", flush=True)
    return LoopLatency.percentiles([r / 2 for r in rtt])


def graph_run(scenario: str, domain: int, executor: str, extra: list[str], tmp: Path) -> dict[str, Any]:
    """One graph run; ``executor`` "shipped" runs each node on its own executor (what a user
    runs), "single" every node on the SingleThreadedExecutor (``PLIANT_EXECUTOR``)."""
    run_dir = tmp / f"{scenario}-{executor}-{domain}"
    env = {k: v for k, v in os.environ.items() if k != "PLIANT_EXECUTOR"}
    if executor != SHIPPED:
        env["PLIANT_EXECUTOR"] = executor
    t0 = time.monotonic()
    proc = subprocess.run([sys.executable, "-m", "pliant_orchestrator.cli", "run", scenario, "--quiet",
                           "--domain-id", str(domain), "--run-dir", str(run_dir), *extra],
                          env=env, cwd=ROOT, capture_output=True, text=True, timeout=900, check=False)
    wall = time.monotonic() - t0
    try:
        summary = json.loads((run_dir / "summary.json").read_text())
    except (OSError, ValueError):
        return {"ok": False, "error": proc.stdout[-500:] + proc.stderr[-500:], "wall_s": wall, "run_dir": str(run_dir)}
    m = summary["metrics"]
    cpu = {name: n.get("cpu_core_fraction") for name, n in summary["nodes"].items()}
    # Per process: a container's nodes all report their process's share, so it counts once.
    per_process = {n.get("container") or name: n.get("cpu_core_fraction") for name, n in summary["nodes"].items()}
    busiest = max((v, k) for k, v in cpu.items() if v is not None) if any(cpu.values()) else (None, "")
    failed = [f"{e['metric']}={e['value']}" for e in summary.get("expectations", []) if not e["ok"]]
    # The processes that answer each finger state (a container counts once), and their nodes.
    answering_nodes = [n["pids"][0] for name, n in summary["nodes"].items()
                       if "finger_controller" in name and n.get("pids")]
    answering = set(answering_nodes)
    return {"ok": summary["ok"], "p50_s": m.get("loop_latency_p50_s"), "p99_s": m.get("loop_latency_p99_s"),
            "rtf": m.get("sim_real_time_factor"), "cpu_max_core": busiest[0], "cpu_max_node": busiest[1],
            "cpu_orchestrator": summary.get("orchestrator_cpu_core_fraction"), "nodes": len(cpu),
            "goal": ", ".join(failed) or "met", "wall_s": wall, "period_s": PERIODS.get(scenario, PERIOD_S),
            "run_dir": str(run_dir),
            "answering_processes": len(answering), "cpu_per_process": per_process,
            "nodes_per_process": -(-len(answering_nodes) // len(answering)) if answering else 0}


def slow(r: dict[str, Any]) -> bool:
    """The row's simulator did not keep real time (its achieved factor below RTF_GOAL)."""
    return r.get("rtf") is not None and r["rtf"] < RTF_GOAL


def late(r: dict[str, Any]) -> bool:
    """The row's p99 latency is beyond two control periods (the latency goal)."""
    return r.get("p99_s") is not None and r["p99_s"] > 2 * r["period_s"] + 1e-9


def keep_if_missed(r: dict[str, Any], label: str) -> str | None:
    """A row that failed, missed its scenario's expectations, real time or its p99 goal keeps
    its run directory (logs, summary, trace) under ./runs/bench-loop — the benchmark's own
    are temporary — so that a miss seen once can be looked into. Returns where, or None."""
    missed = (not r.get("ok") or r.get("goal", "met") != "met" or slow(r)
              or late(r))
    src = Path(r.get("run_dir", ""))
    if not missed or not src.is_dir():
        return None
    name = "".join(c if c.isalnum() or c in "-_" else "_" for c in label)
    dest = Path.cwd() / "runs" / "bench-loop" / f"{name}-{time.strftime('%Y%m%d-%H%M%S')}"
    shutil.copytree(src, dest)
    return str(dest)


def fmt(v: Any, scale: float = 1.0, spec: str = ".2f") -> str:
    return "—" if v is None else format(v * scale, spec)


def layout(r: dict[str, Any]) -> str:
    """The answering processes, and their nodes each where a process holds more than one: 4x9."""
    count, per = r.get("answering_processes", 0), r.get("nodes_per_process", 0)
    return f"{count}x{per}" if per > 1 else str(count)


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(prog="pliant bench loop", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="only the default loops (no single-process or "
                    "n_boundary 72/144 rows)")
    ap.add_argument("--only", metavar="LABEL[,LABEL]", default="",
                    help="run only these rows (their labels as printed, e.g. target_point,target_point_passivity)")
    args = ap.parse_args(argv)
    quick = args.quick
    base = 80 + (os.getpid() % 10)  # a domain id per run of this benchmark
    cases: list[tuple[str, str, str, list[str]]] = [
        ("shape_ellipse", "shape_ellipse", SHIPPED, []),
        ("shape_ellipse_per_finger", "shape_ellipse_per_finger", SHIPPED, []),
        ("shape_ellipse_decentralized", "shape_ellipse_decentralized", SHIPPED, []),
        # The same 36 nodes with the default gains, whose delay margin is ~24 ms.
        ("decentralized (default gains)", "shape_ellipse_decentralized", SHIPPED,
         [f"--set=finger_controller.{k}={v}" for k, v in DEFAULT_GAINS.items()]),
        ("target_point", "target_point", SHIPPED, []),
        ("target_point_passivity", "target_point_passivity", SHIPPED, []),
        ("needle_insertion", "needle_insertion", SHIPPED, []),
    ]
    if not quick:
        cases += [(f"{name} (single)", name, "single", [])
                  for name in ("shape_ellipse_per_finger", "target_point_passivity")]
        for n in (72, 144):
            obj = [f"--set={node}.{k}={v}" for node in ("deformable_sim", "shape_planner", "finger_controller")
                   for k, v in (("n_boundary", n), ("integrator", "implicit"))]
            cases.append((f"shape_ellipse n_boundary={n}", "shape_ellipse", SHIPPED, obj))
    if args.only:
        wanted = [w.strip() for w in args.only.split(",") if w.strip()]
        unknown = sorted(set(wanted) - {c[0] for c in cases})
        if unknown:
            ap.error(f"--only: no row {', '.join(unknown)}; the rows: {', '.join(c[0] for c in cases)}")
        cases = [c for c in cases if c[0] in wanted]
    fingers_of = {scenario: LOOP_FINGERS.get(scenario, HOP_FINGERS) for _, scenario, _, _ in cases}
    hops: dict[int, dict[str, float]] = {}
    for k, fingers in enumerate(sorted(set(fingers_of.values()) | {HOP_FINGERS}, reverse=True)):
        print(f"raw hop: {fingers}-finger JointState echoed by a second process at 100 Hz ...", flush=True)
        hops[fingers] = raw_hop(base + 50 + k, fingers=fingers)
        print(f"  one-way p50 {hops[fingers]['p50_s'] * 1e3:.3f} ms, p99 {hops[fingers]['p99_s'] * 1e3:.3f} ms "
              f"({hops[fingers]['n']:.0f} samples)")
    hop = hops[HOP_FINGERS]
    results: dict[str, dict[str, Any]] = {}
    with tempfile.TemporaryDirectory(prefix="pliant-bench-loop-") as tmp:
        for i, (label, scenario, executor, extra) in enumerate(cases):
            print(f"[{i + 1}/{len(cases)}] {label} ...", flush=True)
            results[label] = graph_run(scenario, base + 1 + i, executor, extra, Path(tmp))
            results[label]["scenario"] = scenario
            results[label]["hop_fingers"] = fingers_of[scenario]
            results[label]["overhead_ratio"] = overhead_ratio(results[label], scenario,
                                                              hops[fingers_of[scenario]]["p50_s"])
            kept = keep_if_missed(results[label], label)
            if kept:
                results[label]["kept_run_dir"] = kept
                print(f"  missed its goal: run directory kept at {kept}", flush=True)
    # The same fan-out without the nodes' work: as many echo processes as each loop has
    # answering processes, each with as many echoing nodes as the loop's have (9 in a
    # container), at the loops' 100 Hz. On two cores most of a many-process loop's latency is
    # the processes waiting for a core, and a container's nodes answer one after another:
    # neither is seen by the two-process hop.
    fan: dict[tuple[int, int, int], dict[str, float]] = {(1, 1, f): h for f, h in hops.items()}
    layouts = {(r.get("answering_processes", 0), r.get("nodes_per_process", 0), r["hop_fingers"])
               for r in results.values()}
    for count, per, fingers in sorted(layouts - set(fan)):
        if not count:
            continue
        print(f"raw fan-out: each {fingers}-finger JointState echoed by {count} processes of {per} node(s) "
              "at 100 Hz ...", flush=True)
        fan[count, per, fingers] = raw_hop(base + len(cases) + 60 + len(fan), echoers=count, per_process=per,
                                           fingers=fingers)
        print(f"  one-way p50 {fan[count, per, fingers]['p50_s'] * 1e3:.3f} ms, "
              f"p99 {fan[count, per, fingers]['p99_s'] * 1e3:.3f} ms")
    for r in results.values():
        f_hop = fan.get((r.get("answering_processes", 0), r.get("nodes_per_process", 0), r["hop_fingers"]))
        r["fanout_ratio"] = None if f_hop is None else overhead_ratio(r, r["scenario"], f_hop["p50_s"])
    for r in results.values():
        if "error" not in r:
            r["misses"] = misses(r)
            r["goals_met"] = not r["misses"]
    print()
    head = (f"{'loop':<36} {'p50 ms':>7} {'p99 ms':>7} {'p99/T':>6} {'procs':>5} {'ovh/hops':>8} {'ovh/fan':>7} "
            f"{'rtf':>5} {'cpu max':>8} {'orch':>6}  goal")
    print(head)
    print("─" * len(head))
    for label, r in results.items():
        if "error" in r:
            print(f"{label:<36} failed to run: {r['error'][-200:]}")
            continue
        ratio = None if r["p99_s"] is None else r["p99_s"] / r["period_s"]
        cpu, orch = fmt(r["cpu_max_core"], 100, ".0f"), fmt(r["cpu_orchestrator"], 100, ".0f")
        print(f"{label:<36} {fmt(r['p50_s'], 1e3):>7} {fmt(r['p99_s'], 1e3):>7} {fmt(ratio, 1, '.2f'):>6} "
              f"{layout(r):>5} {fmt(r.get('overhead_ratio'), 1, '.1f'):>8} "
              f"{fmt(r.get('fanout_ratio'), 1, '.1f'):>7} {fmt(r['rtf']):>5} {cpu:>7}% {orch:>5}%  "
              f"{'; '.join(r['misses']) or 'met'}")
    print("CPU per process, % of a core (a node, or a container by its name):")
    for label, r in results.items():
        shares = sorted(((v, k) for k, v in (r.get("cpu_per_process") or {}).items() if v is not None), reverse=True)
        if shares:
            print(f"  {label}: " + ", ".join(f"{k} {v * 100:.0f}" for v, k in shares[:8]) +
                  (f", ... ({len(shares) - 8} more)" if len(shares) > 8 else ""))
    print(f"raw hop one-way p99 {hop['p99_s'] * 1e3:.3f} ms; goal p99 ≤ 2 control periods "
          f"(finger loops {2 * PERIOD_S * 1e3:.0f} ms, needle {2 * PERIODS['needle_insertion'] * 1e3:.0f} ms); "
          "p99/T = p99 over one period; procs = the processes answering each state (x the nodes in each); "
          "ovh/hops = a finger loop's "
          "p50 over its two raw hops (goal ≤ 2; the needle's sim-time latency moves in 10 ms steps: not rated); "
          "ovh/fan = the same over two raw hops of the loop's own fan-out: as many echo processes, each with "
          "as many echoing nodes, as the loop has answering; goal = what a row misses of its scenario's "
          f"expectations, real time (rtf ≥ {RTF_GOAL:g}), the p99 goal and the overhead goal, else met")
    line = {"raw_hop_p50_s": hop["p50_s"], "raw_hop_p99_s": hop["p99_s"],
            "raw_hop_p50_s_by_fingers": {str(f): h["p50_s"] for f, h in sorted(hops.items())},
            "raw_fanout_hop_p50_s": {f"{c}x{per} ({f} fingers)": h["p50_s"]
                                     for (c, per, f), h in sorted(fan.items())},
            "loops": {k: {f: v.get(f) for f in ("p50_s", "p99_s", "period_s", "rtf", "cpu_max_core", "overhead_ratio",
                                                "answering_processes", "nodes_per_process", "fanout_ratio",
                                                "ok", "goals_met", "cpu_per_process", "kept_run_dir")}
                      for k, v in results.items()}}
    print(json.dumps(line))
    return 0 if all(r.get("ok") for r in results.values()) else 1


if __name__ == "__main__":
    sys.path.insert(0, str(ROOT / "src" / "pliant_core"))
    sys.exit(main(sys.argv[1:]))
