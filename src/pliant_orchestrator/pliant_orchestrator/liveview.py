"""``--foxglove``: a run (or a bag being played) watched live in Foxglove.

Adds two nodes of package pliant_viz: ``foxglove_bridge`` (every topic of the graph over the
Foxglove WebSocket protocol) and, for a scenario with a task report, ``task_markers`` (the
task drawn on ``viz/markers``). Neither is required: a live view that fails does not fail the
run, and the bridge is respawned.
"""

from __future__ import annotations

import dataclasses
import socket
from typing import Any

from pliant_core.errors import ConfigError
from pliant_orchestrator.scenario import NodeSpec, Scenario, resolved_parameters
from pliant_viz.params import MARKER_PARAMS

DEFAULT_PORT = 8765


def check_port(host: str, port: int) -> None:
    """Refuse, before anything starts, a port that another program (or run) already holds."""
    if not 0 <= port <= 65535:
        raise ConfigError(f"--foxglove port must be in 0–65535, got {port}")
    if port == 0:
        return
    with socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET, socket.SOCK_STREAM) as s:
        try:
            s.bind((host, port))
        except OSError as exc:
            raise ConfigError(f"--foxglove: cannot listen on {host}:{port} ({exc.strerror}); choose another port "
                              f"(--foxglove PORT, 0 = any free one)") from None


def uses_sim_time(scenario: Scenario) -> bool:
    return any(bool(resolved_parameters(s).get("use_sim_time", False)) for s in scenario.nodes)


def bridge_spec(port: int, host: str, sim_time: bool, **extra: Any) -> NodeSpec:
    return NodeSpec(name="foxglove_bridge", package="pliant_viz", executable="foxglove_bridge", required=False,
                    respawn=True, parameters={"port": port, "host": host, "sim_time": sim_time, **extra})


def markers_spec(scenario: Scenario, sim_time: bool) -> NodeSpec | None:
    """The task's markers node, with what it draws taken from the scenario's own nodes."""
    from pliant_orchestrator.tasks import by_name

    if scenario.report is None:
        return None
    try:
        task = by_name(scenario.report)
    except ValueError:
        return None
    if task.markers is None or task.name not in MARKER_PARAMS["task"].choices:  # the scenes task_markers draws
        return None
    params: dict[str, Any] = {"task": task.name, "use_sim_time": sim_time, **task.markers(scenario)}
    return NodeSpec(name="task_markers", package="pliant_viz", executable="task_markers", required=False,
                    parameters=params)


def with_live_view(scenario: Scenario, port: int = DEFAULT_PORT, host: str = "127.0.0.1") -> Scenario:
    """The scenario plus the bridge and the task's markers (started first, so that a client
    sees the run from its start)."""
    check_port(host, port)
    sim = uses_sim_time(scenario)
    extra = [s for s in (bridge_spec(port, host, sim), markers_spec(scenario, sim)) if s is not None]
    return dataclasses.replace(scenario, nodes=(*extra, *scenario.nodes))
