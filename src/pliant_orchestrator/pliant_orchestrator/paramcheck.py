"""Every node's parameters checked before any node starts, from the same ``Param`` tables the
nodes declare: a wrong type, a value out of range or a choice not offered is refused with
the node, the parameter and the allowed range named (exit 2), instead of five nodes starting
before the sixth refuses — or a node running at its default while the run records the bad
value as applied."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

from pliant_core.errors import ConfigError
from pliant_core.params import Param, check_value
from pliant_orchestrator.errors import ScenarioError


def _backend(kind: str, name: Any) -> Mapping[str, Param]:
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


def _shape_planner(p: Mapping[str, Any]) -> dict[str, Param]:
    from pliant_core.deformable.config import SIM_PARAMS
    from pliant_core.shape.task import PLANNER_PARAMS, planner_table
    from pliant_nodes.shape_planner import NODE_PARAMS

    try:
        planner = planner_table(p)  # with a plug-in planner's own parameters
    except ConfigError:  # an unknown planner: the whole-node check names the installed ones
        planner = dict(PLANNER_PARAMS)
    return {**planner, **NODE_PARAMS, **SIM_PARAMS}


def _finger_controller(p: Mapping[str, Any]) -> dict[str, Param]:
    from pliant_core.deformable.config import SIM_PARAMS
    from pliant_core.shape.task import CONTROLLER_PARAMS

    if "task" in p:  # the one executable of both tasks until it was cut in two
        raise ConfigError("finger_controller has no parameter 'task': it is the shape task's controller; "
                          "the target task's pushing finger is the executable target_finger_controller")
    return {**CONTROLLER_PARAMS, **SIM_PARAMS}


def _target_finger_controller(p: Mapping[str, Any]) -> dict[str, Param]:
    from pliant_core.target_point.task import CONTROL_PARAMS
    from pliant_nodes.target_finger_controller import NODE_PARAMS

    return {**NODE_PARAMS, **CONTROL_PARAMS}


def _target_planner(p: Mapping[str, Any]) -> dict[str, Param]:
    from pliant_core.target_point.task import PLANNER_PARAMS

    return dict(PLANNER_PARAMS)


def _finger_driver(p: Mapping[str, Any]) -> dict[str, Param]:
    from pliant_nodes.finger_driver import DRIVER_PARAMS

    return {**DRIVER_PARAMS, **_backend("finger", p.get("backend", DRIVER_PARAMS["backend"].default))}


def _needle_actuator(p: Mapping[str, Any]) -> dict[str, Param]:
    from pliant_core.needle.task import ACTUATOR_PARAMS
    from pliant_core.pacing import PACING_PARAMS

    own = {**ACTUATOR_PARAMS, **PACING_PARAMS}
    return {**own, **_backend("needle_actuator", p.get("backend", own["backend"].default))}


def _tracker(p: Mapping[str, Any]) -> dict[str, Param]:
    from pliant_core.needle.task import TRACKER_PARAMS

    return {**TRACKER_PARAMS, **_backend("tracker", p.get("backend", TRACKER_PARAMS["backend"].default))}


def _needle_ekf(p: Mapping[str, Any]) -> dict[str, Param]:
    from pliant_core.needle.task import EKF_PARAMS
    from pliant_nodes.needle_ekf import NODE_PARAMS

    return {**EKF_PARAMS, **NODE_PARAMS}


def _needle_controller(p: Mapping[str, Any]) -> dict[str, Param]:
    from pliant_core.needle.task import CONTROLLER_PARAMS

    return dict(CONTROLLER_PARAMS)


def _needle_target(p: Mapping[str, Any]) -> dict[str, Param]:
    from pliant_core.needle.task import TARGET_PARAMS

    return dict(TARGET_PARAMS)


def _needle_monitor(p: Mapping[str, Any]) -> dict[str, Param]:
    from pliant_nodes.needle_monitor import NODE_PARAMS

    return dict(NODE_PARAMS)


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


# executable → its parameter table, given the node's resolved parameters (task, backend)
NODE_TABLES: dict[str, Callable[[Mapping[str, Any]], dict[str, Param]]] = {
    "deformable_sim": _sim, "shape_planner": _shape_planner, "finger_controller": _finger_controller,
    "target_finger_controller": _target_finger_controller,
    "target_planner": _target_planner, "finger_driver": _finger_driver, "needle_actuator": _needle_actuator,
    "magnetic_tracker": _tracker, "needle_ekf": _needle_ekf, "needle_controller": _needle_controller,
    "needle_target": _needle_target, "needle_monitor": _needle_monitor, "recorder": _recorder,
    "player": _player, "fuzzer": _fuzzer, "foxglove_bridge": _foxglove_bridge, "task_markers": _task_markers,
}


def _needle_ekf_whole(p: Mapping[str, Any]) -> None:
    from pliant_core.needle.task import EKF_PARAMS, make_ekf
    from pliant_core.params import resolve_table

    make_ekf(resolve_table(EKF_PARAMS, {k: v for k, v in p.items() if k in EKF_PARAMS}, "needle_ekf"))


def _shape_planner_whole(p: Mapping[str, Any]) -> None:
    """The planner built as the node will build it: a shape it refuses (the estimation
    planner's feature rays must all meet it) is refused before any node starts, not by the
    planner node after the others have (exit 2 mid-run)."""
    from pliant_core.deformable.config import SIM_PARAMS
    from pliant_core.shape.task import make_planner, planner_table

    table = planner_table(p)
    make_planner({k: v for k, v in p.items() if k in table}, {k: v for k, v in p.items() if k in SIM_PARAMS})


# executable → a check of values that bind each other (e.g. a start value inside its bounds)
NODE_WHOLE_CHECKS: dict[str, Callable[[Mapping[str, Any]], None]] = {
    "needle_ekf": _needle_ekf_whole, "shape_planner": _shape_planner_whole}


def check_parameters(label: str, executable: str, resolved: Mapping[str, Any]) -> None:
    """ScenarioError naming ``label.param`` for the first value its table refuses."""
    table_of = NODE_TABLES.get(executable)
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
    whole = NODE_WHOLE_CHECKS.get(executable)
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

    for node, name in keys:
        for spec in scenario.nodes:
            if node not in (spec.label, spec.name) or name.split(".", 1)[0] in ROS_PARAMS:
                continue
            table_of = NODE_TABLES.get(spec.executable)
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
