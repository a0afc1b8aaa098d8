"""The tasks a scenario can run, each described once: which nodes make a scenario that task,
how experiment mode runs it, which options it takes, the traces it leaves, its figures and
what the live view's markers draw.

``pliant experiment``, the run's report (``report:`` of a scenario) and the bag plots look a
task up here instead of each testing for needle, target and shape nodes in its own if-chain.
The three tasks of Pliant are built in; a package of a lab's own adds one with an entry point
in group ``pliant.tasks`` naming a :class:`Task` (its runner and report are its own code).
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, fields
from importlib.metadata import entry_points
from pathlib import Path
from typing import TYPE_CHECKING, Any

from pliant_core.errors import ConfigError

if TYPE_CHECKING:
    from pliant_core.params import Param
    from pliant_orchestrator.scenario import Scenario

ENTRY_POINT_GROUP = "pliant.tasks"
TableOf = Callable[[Mapping[str, Any]], "dict[str, Param]"]


@dataclass(frozen=True)
class ExperimentOptions:
    """What ``pliant experiment`` may pass on to a task (each task names the ones it takes)."""

    # seeded runs instead of the scenario's own case (0: the scenario's)
    seeds: int = field(default=0, metadata={"flag": "--seeds"})
    # commands applied this long after the state they answer
    command_delay_s: float = field(default=0.0, metadata={"flag": "--command-delay"})


def option_flag(name: str) -> str:
    """The command-line flag of ExperimentOptions field ``name``."""
    return str(next(f.metadata["flag"] for f in fields(ExperimentOptions) if f.name == name))


# (scenario, run directory, progress output, options, each seeded run's metrics appended) → metrics
Runner = Callable[["Scenario", Path, Callable[[str], None], ExperimentOptions, list[dict[str, float]]],
                  dict[str, float]]


@dataclass(frozen=True)
class Task:
    """One task: how to recognise, run and draw it."""

    name: str  # also its report kind (a scenario's ``report:``)
    executables: tuple[str, ...]  # a scenario with any of these nodes is this task; () = any other
    what: str  # the scenarios it means, for messages: "needle scenarios (a needle_controller)"
    options: frozenset[str]  # the ExperimentOptions fields it takes beyond their defaults
    run: Runner
    report: Callable[[Path], list[Path]]  # figures from the traces in a run directory
    traces: Callable[[Path], list[str]]  # the trace files it left in a run directory
    # The live view's task_markers parameters drawn from the scenario (None: no markers).
    markers: Callable[[Scenario], dict[str, Any]] | None = None
    # (bag, its topics with messages, folder) → the trace files rebuilt there from the bag
    # ([] when the bag holds no run of this task; None: the task has no bag plots).
    from_bag: Callable[[Path, set[str], Path], list[str]] | None = None
    # executable → its parameter table given the node's resolved parameters: a scenario's values
    # are checked against it before any node starts (executables every task may use, such as
    # deformable_sim, are pliant_orchestrator.paramcheck's)
    node_tables: Mapping[str, TableOf] = field(default_factory=dict)
    # executable → a check of values that bind each other (ConfigError), before any node starts
    whole_checks: Mapping[str, Callable[[Mapping[str, Any]], None]] = field(default_factory=dict)


def _run_needle(scenario: Scenario, run_dir: Path, say: Callable[[str], None], o: ExperimentOptions,
                per_run: list[dict[str, float]]) -> dict[str, float]:
    from pliant_orchestrator.experiment import run_needle_task

    return run_needle_task(scenario, run_dir, say, o.seeds, per_run)


def _run_target(scenario: Scenario, run_dir: Path, say: Callable[[str], None], o: ExperimentOptions,
                per_run: list[dict[str, float]]) -> dict[str, float]:
    from pliant_orchestrator.experiment import run_target_task

    return run_target_task(scenario, run_dir, say)


def _run_shape(scenario: Scenario, run_dir: Path, say: Callable[[str], None], o: ExperimentOptions,
               per_run: list[dict[str, float]]) -> dict[str, float]:
    from pliant_orchestrator.experiment import run_shape_task

    return run_shape_task(scenario, run_dir, say, o.command_delay_s)


def _first(scenario: Scenario, executable: str) -> dict[str, Any]:
    from pliant_orchestrator.scenario import resolved_parameters

    return next((resolved_parameters(s) for s in scenario.nodes if s.executable == executable), {})


def _shape_markers(scenario: Scenario) -> dict[str, Any]:
    from pliant_core.shape.task import PLANNER_PARAMS

    planner = _first(scenario, "shape_planner")
    return {"desired_shape": str(planner.get("desired_shape", PLANNER_PARAMS["desired_shape"].default))}


def _target_markers(scenario: Scenario) -> dict[str, Any]:
    from pliant_core.target_point.task import PLANNER_PARAMS

    planner = _first(scenario, "target_planner")
    return {"goal": [float(v) for v in planner.get("goal", PLANNER_PARAMS["goal"].default)]}


def _needle_report(run_dir: Path) -> list[Path]:
    from pliant_orchestrator.reports import needle_report

    return needle_report(run_dir)


def _target_report(run_dir: Path) -> list[Path]:
    from pliant_orchestrator.reports import target_report

    return target_report(run_dir)


def _shape_report(run_dir: Path) -> list[Path]:
    from pliant_orchestrator.reports import shape_report

    return shape_report(run_dir)


def _needle_from_bag(bag: Path, topics: set[str], out: Path) -> list[str]:
    from pliant_bag.traces import needle_trace

    return _saved(needle_trace(bag, topics), out / "needle_trace.npz")


def _target_from_bag(bag: Path, topics: set[str], out: Path) -> list[str]:
    from pliant_bag.traces import target_trace

    return _saved(target_trace(bag, topics), out / "target_trace.npz")


def _shape_from_bag(bag: Path, topics: set[str], out: Path) -> list[str]:
    from pliant_bag.traces import shape_trace

    return _saved(shape_trace(bag, topics), out / "shape_trace.npz")


def _saved(trace: Any, path: Path) -> list[str]:
    if trace is None:
        return []
    trace.save(path)
    return [path.name]


# The nodes' parameter tables, checked before any node starts (pliant_orchestrator.paramcheck).

def _needle_actuator(p: Mapping[str, Any]) -> dict[str, Param]:
    from pliant_core.needle.task import ACTUATOR_PARAMS
    from pliant_core.pacing import PACING_PARAMS
    from pliant_orchestrator.paramcheck import backend_params

    own = {**ACTUATOR_PARAMS, **PACING_PARAMS}
    return {**own, **backend_params("needle_actuator", p.get("backend", own["backend"].default))}


def _tracker(p: Mapping[str, Any]) -> dict[str, Param]:
    from pliant_core.needle.task import TRACKER_PARAMS
    from pliant_orchestrator.paramcheck import backend_params

    return {**TRACKER_PARAMS, **backend_params("tracker", p.get("backend", TRACKER_PARAMS["backend"].default))}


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


def _needle_ekf_whole(p: Mapping[str, Any]) -> None:
    from pliant_core.needle.task import EKF_PARAMS, make_ekf
    from pliant_core.params import resolve_table

    make_ekf(resolve_table(EKF_PARAMS, {k: v for k, v in p.items() if k in EKF_PARAMS}, "needle_ekf"))


NEEDLE_TABLES: dict[str, TableOf] = {
    "needle_actuator": _needle_actuator, "magnetic_tracker": _tracker, "needle_ekf": _needle_ekf,
    "needle_controller": _needle_controller, "needle_target": _needle_target, "needle_monitor": _needle_monitor}


def _target_planner(p: Mapping[str, Any]) -> dict[str, Param]:
    from pliant_core.target_point.task import PLANNER_PARAMS

    return dict(PLANNER_PARAMS)


def _target_finger_controller(p: Mapping[str, Any]) -> dict[str, Param]:
    from pliant_core.target_point.task import CONTROL_PARAMS
    from pliant_nodes.target_finger_controller import NODE_PARAMS

    return {**NODE_PARAMS, **CONTROL_PARAMS}


TARGET_TABLES: dict[str, TableOf] = {"target_planner": _target_planner,
                                     "target_finger_controller": _target_finger_controller}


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


def _shape_planner_whole(p: Mapping[str, Any]) -> None:
    """The planner built as the node will build it: a shape it refuses (the estimation
    planner's feature rays must all meet it) is refused before any node starts, not by the
    planner node after the others have (exit 2 mid-run)."""
    from pliant_core.deformable.config import SIM_PARAMS
    from pliant_core.shape.task import make_planner, planner_table

    table = planner_table(p)
    make_planner({k: v for k, v in p.items() if k in table}, {k: v for k, v in p.items() if k in SIM_PARAMS})


SHAPE_TABLES: dict[str, TableOf] = {"shape_planner": _shape_planner, "finger_controller": _finger_controller}


BUILTIN: tuple[Task, ...] = (
    Task("needle", ("needle_controller",), "needle scenarios (a needle_controller)", frozenset({"seeds"}),
         run=_run_needle, report=_needle_report, traces=lambda d: ["needle_trace.npz"], markers=lambda s: {},
         from_bag=_needle_from_bag, node_tables=NEEDLE_TABLES, whole_checks={"needle_ekf": _needle_ekf_whole}),
    Task("target", ("target_planner",), "target-point scenarios (a target_planner)", frozenset(),
         run=_run_target, report=_target_report, traces=lambda d: ["target_trace.npz"], markers=_target_markers,
         from_bag=_target_from_bag, node_tables=TARGET_TABLES),
    Task("shape", (), "shape scenarios (shape_planner and finger_controllers)", frozenset({"command_delay_s"}),
         run=_run_shape, report=_shape_report, traces=lambda d: sorted(p.name for p in d.glob("shape_trace*.npz")),
         markers=_shape_markers, from_bag=_shape_from_bag, node_tables=SHAPE_TABLES,
         whole_checks={"shape_planner": _shape_planner_whole}),
)


@functools.cache
def all_tasks() -> tuple[Task, ...]:
    """The built-in tasks, then those installed packages add (entry-point group ``pliant.tasks``).

    Read once per process: every scenario check, task lookup and report asks for them.
    """
    found = list(BUILTIN)
    for ep in entry_points(group=ENTRY_POINT_GROUP):
        try:
            task = ep.load()
        except Exception as exc:  # a third-party package that fails to import: say which
            raise ValueError(f"task plug-in {ep.name!r} ({ep.value}) cannot be loaded: {exc}") from None
        if not isinstance(task, Task):
            raise ValueError(f"task plug-in {ep.name!r} ({ep.value}) is not a pliant_orchestrator.tasks.Task")
        if any(t.name == task.name for t in found):
            raise ValueError(f"task plug-in {ep.name!r} ({ep.value}) names task {task.name!r}, which exists")
        from pliant_orchestrator.paramcheck import SHARED_TABLES

        taken = sorted(set(task.node_tables) & (set(SHARED_TABLES) | {e for t in found for e in t.node_tables}))
        if taken:
            raise ValueError(f"task plug-in {ep.name!r} ({ep.value}) declares parameter tables of "
                             f"{', '.join(taken)}, which another task or Pliant itself declares")
        found.insert(len(found) - 1, task)  # before shape, which takes any scenario no other task claims
    return tuple(found)


def task_names() -> tuple[str, ...]:
    return tuple(t.name for t in all_tasks())


def by_name(name: str) -> Task:
    """The task called ``name`` (ValueError naming the known ones)."""
    for t in all_tasks():
        if t.name == name:
            return t
    raise ValueError(f"unknown task {name!r}; known: {', '.join(task_names())}")


def task_of(scenario: Scenario) -> Task:
    """The task ``scenario`` runs: the first whose executables it has, else the catch-all."""
    executables = {n.executable for n in scenario.nodes}
    tasks = all_tasks()
    for t in tasks:
        if t.executables and executables & set(t.executables):
            return t
    return next(t for t in tasks if not t.executables)


def refused_options(task: Task, options: ExperimentOptions) -> list[str]:
    """The options given (not at their defaults) that ``task`` does not take."""
    default = ExperimentOptions()
    return [f.name for f in fields(options)
            if getattr(options, f.name) != getattr(default, f.name) and f.name not in task.options]
