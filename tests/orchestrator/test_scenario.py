"""Scenario validation happens before anything starts, with errors naming the bad field."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path
from typing import Any

import pytest
import yaml

from pliant_core.contract import load_contract
from pliant_orchestrator.launcher import ros_args
from pliant_orchestrator.paramcheck import check_scenario
from pliant_orchestrator.run import with_recorder
from pliant_orchestrator.scenario import (
    ScenarioError,
    apply_overrides,
    available_scenarios,
    load_scenario,
    parse_override,
    parse_scenario,
    resolved_parameters,
)

ROOT = Path(__file__).resolve().parents[2]


def base() -> dict[str, Any]:
    return {
        "nodes": [{"name": "p", "package": "pliant_nodes", "executable": "pliant_probe"}],
        "end": {"duration_s": 1.0},
    }


def test_every_shipped_scenario_validates() -> None:
    names = available_scenarios()
    assert "sim_smoke" in names
    for name in names:
        sc = load_scenario(name)
        assert sc.nodes
        check_scenario(sc)  # every shipped value within its node's table
    hetero = load_scenario("shape_heterogeneous")  # two simulators, each in its namespace, both started
    assert hetero.ready_calls(load_contract()) == [("sim_resume", "/position_based/sim/resume"),
                                                   ("sim_resume", "/proposed/sim/resume")]


@pytest.mark.parametrize(
    ("mutate", "message"),
    [
        (lambda d: d["nodes"][0].update(package="no_such_pkg"), r"node 'p'.*package 'no_such_pkg' is not installed"),
        (lambda d: d["nodes"][0].update(executable="nope"), r"no executable 'nope'; it has: .*pliant_probe"),
        (lambda d: d["nodes"][0].update(params_files=["params/missing.yaml"]), r"'params/missing.yaml' does not exist"),
        (lambda d: d["nodes"][0].update(respawn="yes"), r"respawn: must be true or false"),
        (lambda d: d["nodes"][0].update(colour="red"), r"unknown field\(s\) \['colour'\]"),
        (lambda d: d["nodes"][0].pop("executable"), r"missing required field 'executable'"),
        (lambda d: d["nodes"][0].update(parameters={"x": {"a": 1}}), r"parameters.x: a parameter must be"),
        (lambda d: d["nodes"].append(dict(d["nodes"][0])), r"two nodes are named '/p'"),
        (lambda d: d.update(end={}), r"end needs duration_s or on_complete"),
        (lambda d: d.update(end={"duration_s": -3}), r"end.duration_s: must be a finite number > 0"),
        (lambda d: d.update(end={"on_complete": ["ghost"]}), r"on_complete names unknown node 'ghost'"),
        (lambda d: d.update(end={"duration_s": 1, "clock": "lunar"}), r"end.clock must be one of"),
        (lambda d: d.update(ready={"topics": ["no_topic"]}), r"'no_topic' is not a topic id of the contract"),
        (lambda d: d.update(ready={"call": ["no_service"]}), r"'no_service' is not a Trigger service id .*sim_resume"),
        (lambda d: d.update(nodes=[]), r"'nodes' must be a non-empty list"),
        (lambda d: d.update(extra=1), r"unknown key\(s\) \['extra'\]"),
    ],
)
def test_malformed_scenario_is_rejected_with_a_clear_error(mutate: Any, message: str) -> None:
    data = base()
    mutate(data)
    with pytest.raises(ScenarioError, match=message):
        parse_scenario(data, cfg=ROOT / "config")


def test_malformed_yaml_params_file(tmp_path: Path) -> None:
    (tmp_path / "bad.yaml").write_text("a: [1\n")
    data = base()
    data["nodes"][0]["params_files"] = ["bad.yaml"]
    with pytest.raises(ScenarioError, match="malformed YAML"):
        parse_scenario(data, cfg=tmp_path)


def test_params_file_whose_top_level_is_not_a_mapping(tmp_path: Path) -> None:
    (tmp_path / "list.yaml").write_text("- ros__parameters: {rate_hz: 5.0}\n")
    data = base()
    data["nodes"][0]["params_files"] = ["list.yaml"]
    with pytest.raises(ScenarioError, match=r"list.yaml must map node names .* its top level is a list"):
        parse_scenario(data, cfg=tmp_path)


def test_unknown_scenario_lists_the_available_ones() -> None:
    with pytest.raises(ScenarioError, match=r"available: .*sim_smoke"):
        load_scenario("no_such_scenario")


def test_overrides_are_typed_and_checked() -> None:
    assert parse_override("p.rate_hz=12.5") == ("p", "rate_hz", 12.5)
    assert parse_override("p.name=abc") == ("p", "name", "abc")
    assert parse_override("p.flag=true") == ("p", "flag", True)
    sc = parse_scenario(base(), cfg=ROOT / "config")
    sc2 = apply_overrides(sc, ["p.rate_hz=7"], duration_s=4.0)
    assert sc2.node("p").parameters["rate_hz"] == 7
    assert sc2.end.duration_s == 4.0
    with pytest.raises(ScenarioError, match="has no node 'q'"):
        apply_overrides(sc, ["q.rate_hz=7"])
    with pytest.raises(ScenarioError, match=r"expected node\.param=value"):
        parse_override("rate_hz=7")


def test_a_bare_json_value_is_passed_as_its_json_text() -> None:
    """--set shape_planner.desired_shape={"kind": ...} without YAML quoting: the JSON text the
    parameter takes (it used to be refused as "a bool, int, float, string or a list")."""
    node, param, value = parse_override('shape_planner.desired_shape={"kind":"circle","radius":0.05}')
    assert (node, param) == ("shape_planner", "desired_shape")
    assert json.loads(value) == {"kind": "circle", "radius": 0.05}
    _, _, regions = parse_override('deformable_sim.regions=[{"kind": "circle", "radius": 0.01}]')
    assert json.loads(regions) == [{"kind": "circle", "radius": 0.01}]
    assert parse_override("p.goal=[0.01, 0.02]")[2] == [0.01, 0.02], "a flat list stays a list parameter"


def test_ros_args_and_resolved_parameters(tmp_path: Path) -> None:
    f = tmp_path / "p.yaml"
    f.write_text(yaml.safe_dump({"/**": {"ros__parameters": {"rate_hz": 5.0, "exit_code": 1}},
                                 "/other/node": {"ros__parameters": {"rate_hz": 99.0}}}))
    data = base()
    data["nodes"][0].update(namespace="ns", params_files=[str(f)], parameters={"rate_hz": 8.0},
                            remappings={"probe/heartbeat": "beat"})
    spec = parse_scenario(data, cfg=tmp_path).node("p")
    assert spec.fqn == "/ns/p"
    args = ros_args(spec)
    assert args[:3] == ["--ros-args", "-r", "__node:=p"]
    assert ["-r", "__ns:=/ns"] == args[3:5]
    assert ["--params-file", str(f)] == args[5:7]
    assert "rate_hz:=8.0" in args and "probe/heartbeat:=beat" in args
    assert resolved_parameters(spec) == {"rate_hz": 8.0, "exit_code": 1}


def _composed() -> dict[str, Any]:
    probe = {"package": "pliant_nodes", "executable": "pliant_probe"}
    return {"nodes": [{"name": "a", "namespace": "x", "container": "box", **probe},
                      {"name": "solo", **probe},
                      {"name": "b", "container": "box", **probe}],
            "end": {"duration_s": 1.0}}


def test_nodes_naming_a_container_share_one_process() -> None:
    from pliant_orchestrator.launcher import container_command
    from pliant_orchestrator.scenario import ContainerSpec

    sc = parse_scenario(_composed())
    procs = sc.processes()
    assert [p.label for p in procs] == ["box", "solo"]  # at the place of its first node
    box = procs[0]
    assert isinstance(box, ContainerSpec) and box.fqns == ("/x/a", "/b")
    cmd = container_command(box)
    assert cmd[-2] == "--spec" and "pliant_nodes.container:main" in cmd
    import json

    spec = json.loads(cmd[-1])
    assert [(n["label"], n["executable"]) for n in spec] == [("x.a", "pliant_probe"), ("b", "pliant_probe")]
    assert spec[0]["args"][:5] == ["--ros-args", "-r", "__node:=a", "-r", "__ns:=/x"]
    assert sc.to_dict()["nodes"][1]["container"] is None and sc.to_dict()["nodes"][2]["container"] == "box"


@pytest.mark.parametrize(
    ("mutate", "message"),
    [
        (lambda d: d["nodes"][0].update(container="no good"), r"container: 'no good' must match"),
        (lambda d: d["nodes"][0].update(container="solo"), r"container 'solo' has the name of a node"),
        (lambda d: d["nodes"][2].update(respawn=True),
         r"nodes of container 'box' disagree on respawn \(x.a: False, b: True\)"),
        (lambda d: d["nodes"][0].update(package="pliant_bag", executable="recorder"),
         r"pliant_bag/recorder cannot be composed: .*no pliant.components entry point"),
    ],
)
def test_malformed_containers_are_rejected(mutate: Any, message: str) -> None:
    data = _composed()
    mutate(data)
    with pytest.raises(ScenarioError, match=message):
        parse_scenario(data)


def test_readme_topics_and_parameter_tables_are_current() -> None:
    from pliant_orchestrator.docs import update_readme

    assert update_readme(check=True) == [], "README tables are stale: run scripts/pliant docs"


def test_a_requested_recording_is_required_and_never_overwrites(tmp_path: Path) -> None:
    scenario = load_scenario("shape_ellipse")
    rec = with_recorder(scenario, tmp_path)
    spec = rec.nodes[0]
    assert spec.executable == "recorder" and spec.required, "a recorder that fails fails the run"
    assert spec.parameters["output"] == str((tmp_path / "bag").resolve())
    (tmp_path / "bag").mkdir()
    with pytest.raises(ScenarioError, match="exists already"):
        with_recorder(scenario, tmp_path)


@pytest.mark.parametrize(("override", "message"), [
    ("needle_actuator.max_speed=abc", r"needle_actuator.max_speed must be a finite number, got 'abc'"),
    ("needle_actuator.max_speed=0,005", r"needle_actuator.max_speed must be a finite number"),
    ("needle_actuator.max_speed=-1", r"needle_actuator.max_speed = -1.0 is outside its range"),
    ("needle_actuator.max_speed=.nan", r"needle_actuator.max_speed must be a finite number"),
    ("needle_ekf.confirm_after=2.5", r"needle_ekf.confirm_after must be an integer"),
    ("magnetic_tracker.backend=7", r"magnetic_tracker.backend must be a string"),
    ("needle_ekf.measurement_sigma=0.005", r"needle_ekf: EKF sigma 0.005 m must lie in \[sigma_min, sigma_max\]"),
])
def test_a_bad_value_is_refused_before_any_node_starts(override: str, message: str) -> None:
    sc = apply_overrides(load_scenario("needle_insertion"), [override])
    with pytest.raises(ScenarioError, match=message):
        check_scenario(sc)


def test_a_bad_value_in_a_later_params_file_is_refused(tmp_path: Path) -> None:
    (tmp_path / "late.yaml").write_text("needle_actuator:\n  ros__parameters:\n    max_speed: fast\n")
    sc = load_scenario("needle_insertion")
    nodes = tuple(replace(n, params_files=(*n.params_files, tmp_path / "late.yaml")) if n.name == "needle_actuator"
                  else n for n in sc.nodes)
    with pytest.raises(ScenarioError, match=r"needle_actuator.max_speed must be a finite number, got 'fast'"):
        check_scenario(replace(sc, nodes=nodes))


def test_a_set_of_a_parameter_the_node_does_not_have_is_refused(capsys: pytest.CaptureFixture[str]) -> None:
    """A typo (target_gain for target_kp) used to be set, recorded as applied and ignored."""
    from pliant_orchestrator.cli import main

    assert main(["experiment", "target_point", "--set", "finger_controller.target_gain=1"]) == 2
    err = capsys.readouterr().err
    assert "finger_controller.target_gain" in err and "has no parameter 'target_gain'" in err, err
    assert "target_kp" in err or "target_ki" in err, "the nearest names are offered"


def test_a_command_delay_is_refused_outside_shape_scenarios_and_its_range(tmp_path: Path,
                                                                         capsys: pytest.CaptureFixture[str]) -> None:
    from pliant_orchestrator.cli import main

    assert main(["experiment", "needle_insertion", "--command-delay", "0.02", "--run-dir", str(tmp_path / "n")]) == 2
    assert "--command-delay is for shape scenarios" in capsys.readouterr().err
    assert main(["experiment", "shape_ellipse", "--command-delay", "nan", "--run-dir", str(tmp_path / "s")]) == 2
    assert "--command-delay must be between 0 and 1 s, got nan" in capsys.readouterr().err


def test_the_old_task_switch_of_finger_controller_points_to_the_target_executable() -> None:
    from pliant_orchestrator.paramcheck import check_parameters

    with pytest.raises(ScenarioError, match=r"finger_controller: finger_controller has no parameter 'task'.*"
                                            r"executable target_finger_controller"):
        check_parameters("finger_controller", "finger_controller", {"task": "target"})
    check_parameters("finger_controller", "target_finger_controller", {"finger": 1, "input_timeout_s": 0.5})
    with pytest.raises(ScenarioError, match=r"finger_controller\.input_timeout_s"):
        check_parameters("finger_controller", "target_finger_controller", {"input_timeout_s": -1.0})


def test_a_shape_the_planner_refuses_is_refused_before_any_node_starts() -> None:
    """The estimation planner's feature rays must meet the shape: a shape beside the object
    used to start every node, then the planner exited 2 mid-run."""
    far = '{"kind": "circle", "radius": 0.01, "centre": [0.2, 0.0]}'
    sc = apply_overrides(load_scenario("shape_ellipse"), ["shape_planner.planner=estimation",
                                                          f"shape_planner.desired_shape={far}"])
    with pytest.raises(ScenarioError, match="shape_planner: a feature ray does not meet the shape"):
        check_scenario(sc)
    check_scenario(apply_overrides(load_scenario("shape_ellipse"), ["shape_planner.planner=estimation"]))


def test_the_topics_table_has_a_row_per_topic() -> None:
    from pliant_core.contract import load_contract
    from pliant_orchestrator.docs import topics_markdown

    c = load_contract()
    table = topics_markdown(c)
    for t in c.topics.values():
        assert f"| `{t.name}` | `{t.type}` |" in table


def test_every_benchmark_says_what_it_measures_and_refuses_unknown_options() -> None:
    # `bench loop --help` once ran the whole four-minute benchmark: no bench parsed its options.
    import subprocess
    import sys

    from pliant_orchestrator.cli import bench_names
    from pliant_orchestrator.scenario import project_root

    names = bench_names()
    assert {"loop", "sim", "bag", "needle"} <= set(names)

    def bench(*args: str) -> subprocess.CompletedProcess[str]:
        return subprocess.run([sys.executable, "-m", "pliant_orchestrator.cli", "bench", *args], cwd=project_root(),
                              capture_output=True, text=True, timeout=120, check=False)

    for name in names:
        res = bench(name, "--help")
        assert res.returncode == 0 and f"usage: pliant bench {name}" in res.stdout, (name, res.stderr[-500:])
    res = bench("loop", "--quik")
    assert res.returncode == 2 and "unrecognized arguments: --quik" in res.stderr
    res = bench("nosuch")
    assert res.returncode != 0 and "unknown benchmark 'nosuch'; available: " in res.stderr
