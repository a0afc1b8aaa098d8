"""A run spread over several hosts (``--only``): which processes start here, how discovery
reaches the others, and how their nodes are watched from here."""

from __future__ import annotations

import time
from typing import Any

from pliant_orchestrator.errors import ScenarioError
from pliant_orchestrator.scenario import ContainerSpec, NodeSpec, ProcessSpec, Scenario


def discovery_env(discovery: str, peers: tuple[str, ...]) -> dict[str, str]:
    """The environment of every process of a run: how far DDS discovery looks, and the static
    peers it always asks (other hosts when multicast does not reach them)."""
    if discovery not in ("localhost", "subnet"):
        raise ScenarioError(f"--discovery must be localhost or subnet, got {discovery!r}")
    env = {"ROS_AUTOMATIC_DISCOVERY_RANGE": discovery.upper()}
    if peers:
        env["ROS_STATIC_PEERS"] = ";".join(peers)
    return env


def members(p: ProcessSpec) -> tuple[NodeSpec, ...]:
    """The nodes a process hosts."""
    return p.nodes if isinstance(p, ContainerSpec) else (p,)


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
    hosts = [p for p in procs if any({n.name, n.label, n.fqn} & wanted for n in members(p))]
    here = {n.fqn for p in hosts for n in members(p)}
    return hosts, [n for n in scenario.nodes if n.fqn not in here]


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


def external_entry(n: NodeSpec, monitor: Any, liveness: dict[str, tuple[str, str, float]]) -> dict[str, Any]:
    """What this host saw of a node another host runs (its ``nodes`` entry in summary.json)."""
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
