"""Every node's parameters checked before any node starts, from the same ``Param`` tables the
nodes declare: a wrong type, a value out of range or a choice not offered is refused with
the node, the parameter and the allowed range named (exit 2), instead of five nodes starting
before the sixth refuses — or a node running at its default while the run records the bad
value as applied.

Each task declares its own nodes' tables (``Task.node_tables``, ``Task.whole_checks``); the
tables of nodes every task may use (simulator, finger driver, bag and live-view nodes) are
here."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

from pliant_core.errors import ConfigError
from pliant_core.params import Param, check_value
from pliant_orchestrator.errors import ScenarioError

TableOf = Callable[[Mapping[str, Any]], dict[str, Param]]


def backend_params(kind: str, name: Any) -> Mapping[str, Param]:
    """A device backend's own PARAMS (the node declares them too); none when unknown here —
    the node itself names the installed backends then."""
    try:
        from pliant_drivers.registry import backend_class

        return dict(getattr(backend_class(kind, str(name)), "PARAMS", None) or {})
    except Exception:  # an unknown backend is the node's error to report, with the list
        return {}


def _sim(p: Mapping[str, Any]) -> dict[str, Param]:
    from pliant_core.deformable.config import SIM_PARAMS
    from pliant_nodes.deformable_sim import NODE_PARAMS

    return {**NODE_PARAMS, **SIM_PARAMS}


def _finger_driver(p: Mapping[str, Any]) -> dict[str, Param]:
    from pliant_nodes.finger_driver import DRIVER_PARAMS

    return {**DRIVER_PARAMS, **backend_params("finger", p.get("backend", DRIVER_PARAMS["backend"].default))}


def _recorder(p: Mapping[str, Any]) -> dict[str, Param]:
    from pliant_bag.recorder import RECORDER_PARAMS

    return dict(RECORDER_PARAMS)


def _fuzzer(p: Mapping[str, Any]) -> dict[str, Param]:
    from pliant_core.fuzz import FUZZ_PARAMS

    return dict(FUZZ_PARAMS)


def _player(p: Mapping[str, Any]) -> dict[str, Param]:
    from pliant_bag.player import PLAYER_PARAMS

    return dict(PLAYER_PARAMS)


def _foxglove_bridge(p: Mapping[str, Any]) -> dict[str, Param]:
    from pliant_viz.params import BRIDGE_PARAMS

    return dict(BRIDGE_PARAMS)


def _task_markers(p: Mapping[str, Any]) -> dict[str, Param]:
    from pliant_viz.params import MARKER_PARAMS

    return dict(MARKER_PARAMS)


# executable → its parameter table, for the nodes every task may use (each task names its own:
# Task.node_tables)
SHARED_TABLES: dict[str, TableOf] = {
    "deformable_sim": _sim, "finger_driver": _finger_driver, "recorder": _recorder, "player": _player,
    "fuzzer": _fuzzer, "foxglove_bridge": _foxglove_bridge, "task_markers": _task_markers,
}


def node_tables() -> dict[str, TableOf]:
    """executable → its parameter table given the node's resolved parameters (task, backend)."""
    from pliant_orchestrator.tasks import all_tasks

    out = dict(SHARED_TABLES)
    for task in all_tasks():
        out.update(task.node_tables)
    return out


def _foxglove_bridge_whole(p: Mapping[str, Any]) -> None:
    from pliant_viz.params import check_time_queue

    check_time_queue(p)


SHARED_WHOLE_CHECKS: dict[str, Callable[[Mapping[str, Any]], None]] = {"foxglove_bridge": _foxglove_bridge_whole}


def whole_checks() -> dict[str, Callable[[Mapping[str, Any]], None]]:
    """executable → a check of values that bind each other (e.g. a start value inside its bounds)."""
    from pliant_orchestrator.tasks import all_tasks

    return {**SHARED_WHOLE_CHECKS,
            **{exe: check for task in all_tasks() for exe, check in task.whole_checks.items()}}


def check_parameters(label: str, executable: str, resolved: Mapping[str, Any]) -> None:
    """ScenarioError naming ``label.param`` for the first value its table refuses."""
    table_of = node_tables().get(executable)
    if table_of is None:  # a node this project does not ship: it checks its own
        return
    try:
        table = table_of(resolved)
    except ConfigError as exc:
        raise ScenarioError(f"{label}: {exc}") from None
    for name, param in table.items():
        if name in resolved:
            try:
                check_value(name, param, resolved[name])
            except ConfigError as exc:
                raise ScenarioError(f"{label}.{exc}") from None
    whole = whole_checks().get(executable)
    if whole is not None:
        try:
            whole(resolved)
        except ConfigError as exc:
            raise ScenarioError(f"{label}: {exc}") from None


def check_scenario(scenario: Any) -> None:
    """Check every node of ``scenario`` (its params files in order, then its overrides)."""
    from pliant_orchestrator.scenario import resolved_parameters

    for spec in scenario.nodes:
        check_parameters(spec.label, spec.executable, resolved_parameters(spec))


ROS_PARAMS = ("use_sim_time", "qos_overrides", "start_type_description_service")


def check_override_names(scenario: Any, keys: list[tuple[str, str]], what: str = "--set") -> None:
    """Each (node, param) given explicitly (--set, a campaign's keys) names a parameter that
    node declares: a typo would otherwise be set, recorded and ignored by the node."""
    from pliant_orchestrator.scenario import resolved_parameters

    tables = node_tables()
    for node, name in keys:
        for spec in scenario.nodes:
            if node not in (spec.label, spec.name) or name.split(".", 1)[0] in ROS_PARAMS:
                continue
            table_of = tables.get(spec.executable)
            if table_of is None:
                continue
            resolved = resolved_parameters(spec)
            table = table_of(resolved)
            if name not in table:
                close = sorted(table, key=lambda k: _distance(k, name))[:3]
                backend = (f" with backend {resolved.get('backend', table['backend'].default)!r} (a backend's own "
                           "parameters exist only when it is chosen)") if "backend" in table else ""
                if "planner" in table and spec.executable == "shape_planner":
                    backend = (f" with planner {resolved.get('planner', table['planner'].default)!r} (a plug-in "
                               "planner's own parameters exist only when it is chosen)")
                raise ScenarioError(f"{what} {node}.{name}: {spec.label} ({spec.executable}) has no parameter "
                                    f"{name!r}{backend}; nearest: {', '.join(close)}")


def _distance(a: str, b: str) -> int:
    """Edit distance (for "did you mean")."""
    prev = list(range(len(b) + 1))
    for i, ca in enumerate(a, 1):
        cur = [i]
        for j, cb in enumerate(b, 1):
            cur.append(min(prev[j] + 1, cur[j - 1] + 1, prev[j - 1] + (ca != cb)))
        prev = cur
    return prev[-1]
