"""Tasks are described once and found by name or by a scenario's nodes, plug-ins included."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import replace
from pathlib import Path
from typing import Any

import pytest

from pliant_orchestrator import tasks
from pliant_orchestrator.scenario import load_scenario
from pliant_orchestrator.tasks import BUILTIN, ExperimentOptions, Task, by_name, option_flag, refused_options, task_of


@pytest.fixture(autouse=True)
def _fresh_task_list() -> Iterator[None]:
    """The tasks are read once per process: each test here reads them afresh, and leaves none
    of its fake plug-ins behind for the tests after it."""
    tasks.all_tasks.cache_clear()
    yield
    tasks.all_tasks.cache_clear()


@pytest.mark.parametrize(("scenario", "task"), [("needle_insertion", "needle"), ("target_point", "target"),
                                                 ("target_point_passivity", "target"), ("shape_ellipse", "shape"),
                                                 ("shape_ellipse_decentralized", "shape")])
def test_each_shipped_scenario_is_its_task(scenario: str, task: str) -> None:
    assert task_of(load_scenario(scenario)).name == task


def test_options_a_task_does_not_take_are_named() -> None:
    needle, shape = by_name("needle"), by_name("shape")
    assert refused_options(needle, ExperimentOptions(seeds=3)) == []
    assert refused_options(needle, ExperimentOptions(command_delay_s=0.02)) == ["command_delay_s"]
    assert refused_options(shape, ExperimentOptions(seeds=2, command_delay_s=0.02)) == ["seeds"]
    with pytest.raises(ValueError, match="unknown task 'knot'; known: needle, target, shape"):
        by_name("knot")


def test_every_experiment_option_names_the_flag_the_cli_takes() -> None:
    from dataclasses import fields

    from pliant_orchestrator.cli import build_parser

    parser = build_parser()
    for f in fields(ExperimentOptions):
        flag = option_flag(f.name)
        args = parser.parse_args(["experiment", "shape_ellipse", flag, "1"])
        assert getattr(args, flag.removeprefix("--").replace("-", "_")) == 1, flag


class _EntryPoint:
    def __init__(self, name: str, obj: Any) -> None:
        self.name, self.value, self.obj = name, f"lab_pkg:{name}", obj

    def load(self) -> Any:
        if isinstance(self.obj, Exception):
            raise self.obj
        return self.obj


def test_a_plug_in_task_is_found_before_the_catch_all_and_a_broken_one_is_named(monkeypatch: pytest.MonkeyPatch,
                                                                                 tmp_path: Path) -> None:
    suture = Task("suture", ("suture_planner",), "suture scenarios (a suture_planner)", frozenset(),
                  run=lambda *a: {"stitches": 3.0}, report=lambda d: [], traces=lambda d: [])
    monkeypatch.setattr(tasks, "entry_points", lambda group: [_EntryPoint("suture", suture)])
    tasks.all_tasks.cache_clear()  # read once per process: read again with the plug-in installed
    assert [t.name for t in tasks.all_tasks()] == ["needle", "target", "suture", "shape"]
    scenario = load_scenario("shape_ellipse")
    assert task_of(scenario).name == "shape"
    planner = replace(scenario.nodes[0], executable="suture_planner")
    assert task_of(replace(scenario, nodes=(planner, *scenario.nodes[1:]))).name == "suture"
    # its nodes' parameters are checked before any node starts, as the built-in ones are
    from pliant_core.params import Param
    from pliant_orchestrator.paramcheck import check_parameters
    from pliant_orchestrator.scenario import ScenarioError

    table = {"stitches": Param(3, "stitches to place", 1, 10)}
    monkeypatch.setattr(tasks, "entry_points", lambda group: [_EntryPoint("suture", replace(
        suture, node_tables={"suture_planner": lambda p: table}))])
    tasks.all_tasks.cache_clear()
    check_parameters("suture_planner", "suture_planner", {"stitches": 4})
    with pytest.raises(ScenarioError, match=r"suture_planner\.stitches.*1.*10"):
        check_parameters("suture_planner", "suture_planner", {"stitches": 0})
    for bad, why in ((ImportError("no module lab_pkg"), "cannot be loaded: no module lab_pkg"),
                     (object(), "is not a pliant_orchestrator.tasks.Task"),
                     (replace(BUILTIN[0]), "names task 'needle', which exists"),
                     (replace(suture, node_tables={"needle_ekf": lambda p: {}}),
                      "declares parameter tables of needle_ekf, which another task or Pliant itself declares")):
        monkeypatch.setattr(tasks, "entry_points", lambda group, bad=bad: [_EntryPoint("x", bad)])
        tasks.all_tasks.cache_clear()
        with pytest.raises(ValueError, match=why):
            tasks.all_tasks()


def test_the_live_view_markers_come_from_each_task() -> None:
    from pliant_orchestrator.liveview import markers_spec
    from pliant_orchestrator.scenario import resolved_parameters

    def planner(scenario: str, executable: str) -> dict[str, Any]:
        return next(resolved_parameters(n) for n in load_scenario(scenario).nodes if n.executable == executable)

    # What the markers draw is what the scenario's own planner is given.
    shape = markers_spec(load_scenario("shape_ellipse"), False)
    assert shape is not None and shape.parameters == {
        "task": "shape", "use_sim_time": False,
        "desired_shape": planner("shape_ellipse", "shape_planner")["desired_shape"]}
    target = markers_spec(load_scenario("target_point"), True)
    assert target is not None and target.parameters == {
        "task": "target", "use_sim_time": True, "goal": list(planner("target_point", "target_planner")["goal"])}
    needle = markers_spec(load_scenario("needle_insertion"), True)
    assert needle is not None and needle.parameters == {"task": "needle", "use_sim_time": True}
