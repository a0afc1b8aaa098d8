"""The example third-party shape planner (src/pliant_example_planner): found through its
entry point with no edit to the project, its own parameters checked, and run by the
experiment mode and by an unchanged shape_planner node."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from pliant_core.errors import ConfigError, PlanningError
from pliant_core.shape.registry import installed, own_params
from pliant_core.shape.task import contact_guard, make_planner
from pliant_orchestrator.testing import Graph, run_cli

ROOT = Path(__file__).resolve().parents[2]
ELLIPSE = '{"kind": "ellipse", "a": 0.06, "b": 0.04}'


def rest_contacts() -> np.ndarray:
    return contact_guard({}).rest


def arc_steps(planner: object, pts: np.ndarray) -> np.ndarray:
    s, _ = planner.curve.closest(pts)  # type: ignore[attr-defined]
    return np.mod(np.diff(np.append(s, s[0])), planner.curve.length)  # type: ignore[attr-defined]


def test_the_plug_in_is_found_with_its_own_parameters() -> None:
    assert installed()[:3] == ["optimization", "estimation", "shortest_distance"] and "even_arc" in installed()
    assert set(own_params("even_arc")) == {"even_arc_phases"}
    assert own_params("optimization") == {}
    with pytest.raises(ConfigError, match=r"unknown shape planner 'nope'; installed: optimization, .*even_arc"):
        make_planner({"planner": "nope"}, {})
    with pytest.raises(ConfigError, match=r"even_arc_phases = 0 is outside its range"):
        make_planner({"planner": "even_arc", "even_arc_phases": 0}, {})
    with pytest.raises(ConfigError, match="unknown shape_planner parameter"):
        make_planner({"even_arc_phases": 10}, {})  # another planner's parameter: not the chosen one's


def test_even_arc_spaces_the_contacts_evenly_nearest_the_first_ones() -> None:
    p0 = rest_contacts()
    planner = make_planner({"planner": "even_arc", "desired_shape": ELLIPSE, "even_arc_phases": 360}, {})
    assert planner.name == "even_arc"
    targets = planner.plan(p0)
    steps = arc_steps(planner, targets)
    assert np.allclose(steps, planner.curve.length / len(p0), rtol=1e-3), "a curve length / n apart, in order"
    assert np.allclose(planner.reference(p0 + 1e-3), targets), "planned once, from the first contacts"
    cost = float(np.sum((targets - p0) ** 2))
    shifted = planner.curve.point_at(np.mod(planner.curve.closest(targets)[0] + 0.3 * steps[0],
                                            planner.curve.length))
    assert cost < float(np.sum((shifted - p0) ** 2)), "the nearest starting place is kept"
    again = make_planner({"planner": "even_arc", "desired_shape": ELLIPSE}, {})
    again.restore(planner.state())
    assert np.array_equal(again.plan(p0 * 0.5), targets), "a respawned planner keeps the plan"
    far = make_planner({"planner": "even_arc", "desired_shape": '{"kind": "circle", "radius": 0.2}',
                        "max_contact_displacement": 0.05}, {})
    with pytest.raises(PlanningError, match="unreachable"):
        far.plan(p0)


def test_the_experiment_mode_runs_the_plug_in(tmp_path: Path) -> None:
    code, summary, out = run_cli("experiment", "shape_ellipse", "--set", "shape_planner.planner=even_arc",
                                 "--set", "shape_planner.even_arc_phases=360", "--run-dir", str(tmp_path))
    assert code == 0, out[-3000:]
    assert "even_arc planner" in out
    assert summary["metrics"]["rms_error_final_rel"] < 0.01 and all(e["ok"] for e in summary["expectations"])
    code, _, out = run_cli("experiment", "shape_ellipse", "--set", "shape_planner.even_arc_phases=360",
                           "--run-dir", str(tmp_path / "refused"))
    assert code == 2 and "exist only when it is chosen" in out, out[-2000:]


@pytest.mark.graph
def test_an_unchanged_shape_planner_node_runs_the_plug_in(graph: Graph) -> None:
    from geometry_msgs.msg import PolygonStamped, PoseArray
    from sensor_msgs.msg import JointState

    from pliant_core.deformable.config import SIM_PARAMS
    from pliant_nodes import conversions as cv
    from pliant_orchestrator.scenario import NodeSpec, resolved_parameters
    from pliant_orchestrator.testing import contract_qos, wait_until

    params = ROOT / "config" / "params"
    spec = NodeSpec(name="shape_planner", package="pliant_nodes", executable="shape_planner",
                    params_files=(params / "shape_object.yaml", params / "shape_control.yaml"),
                    parameters={"planner": "even_arc", "even_arc_phases": 360, "use_sim_time": False})
    resolved = resolved_parameters(spec)
    sim = {k: v for k, v in resolved.items() if k in SIM_PARAMS}
    proc = graph.start(spec)
    desired = graph.collect(PoseArray, "/shape/desired_contacts", contract_qos("shape_desired_contacts"))
    graph.wait_for_nodes(["/shape_planner"], timeout_s=30)
    fingers = graph.publisher(JointState, "/fingers/state", contract_qos("finger_state"))
    boundary = graph.publisher(PolygonStamped, "/object/boundary", contract_qos("object_boundary"))
    graph.wait_for_subscribers(fingers)
    graph.wait_for_subscribers(boundary)
    p0 = contact_guard(sim).rest
    h = cv.header(cv.stamp_from_seconds(0.0), "world")
    zeros = np.zeros_like(p0)
    assert wait_until(lambda: (fingers.publish(cv.finger_state(h, p0, zeros, zeros)),
                               boundary.publish(cv.polygon_stamped(p0, h)), len(desired) > 0)[2], 20), \
        proc.log_path.read_text()[-2000:]
    expected = make_planner({"planner": "even_arc", "even_arc_phases": 360,
                             "desired_shape": resolved["desired_shape"]}, sim).plan(p0)
    assert np.allclose(cv.points_from_pose_array(desired[0]), expected, atol=1e-9)
    assert "even_arc planner" in proc.log_path.read_text() and proc.poll() is None
