"""What ``summary.json`` says of a run's processes, and the summary printed at its end.

One entry per node; the nodes of a container share its process (its pids, exit codes, CPU
and log), listed once more under ``containers``. CPU is a fraction of one core, from the
graph's readiness to the stop.
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

import yaml

from pliant_orchestrator.expectations import format_results
from pliant_orchestrator.launcher import ManagedProcess
from pliant_orchestrator.scenario import ContainerSpec, NodeSpec

CpuStart = dict[str, tuple[int, float] | None]


def labels(p: ManagedProcess) -> list[str]:
    """The labels of the nodes a process hosts."""
    return [n.label for n in p.spec.nodes] if isinstance(p.spec, ContainerSpec) else [p.name]


def process_entry(p: ManagedProcess, run_dir: Path, cpu: dict[str, float]) -> dict[str, Any]:
    return {"exit_code": p.last_exit_code, "exit_codes": p.exit_codes, "restarts": p.restarts, "pids": p.pids,
            "teardown_watchdog": p.teardown_watchdog,
            "required": p.spec.required, "log": str(p.log_path.relative_to(run_dir)),
            "cpu_core_fraction": cpu.get(p.name)}


def nodes_entries(procs: list[ManagedProcess], run_dir: Path, cpu: dict[str, float],
                  externals: dict[str, dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """``nodes``: each node's process entry with its container (None: a process of its own),
    then what was seen of the other hosts' nodes."""
    return {**{label: {**process_entry(p, run_dir, cpu),
                       "container": p.name if isinstance(p.spec, ContainerSpec) else None}
               for p in procs for label in labels(p)},
            **externals}


def containers_entries(procs: list[ManagedProcess], run_dir: Path, cpu: dict[str, float]) -> dict[str, Any]:
    return {p.name: {**process_entry(p, run_dir, cpu), "nodes": labels(p)}
            for p in procs if isinstance(p.spec, ContainerSpec)}


def cpu_sample(procs: list[ManagedProcess]) -> CpuStart:
    """Where the CPU counters stand now (taken at readiness)."""
    start: CpuStart = {p.name: p.cpu_sample() for p in procs}
    start["(wall)"] = (0, time.monotonic())
    start["(orchestrator)"] = (0, time.process_time())
    return start


def cpu_use(procs: list[ManagedProcess], start: CpuStart) -> dict[str, float]:
    """CPU per process since ``start``, as a fraction of one core (a process restarted in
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


def final_bag_counts(procs: list[ManagedProcess]) -> dict[str, float]:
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

