"""Parameters while a node runs: a controller gain set on a running finger_controller changes
its commands at once; a parameter that cannot take effect (a rate) is refused with a reason;
a gain outside its range or of the wrong type is refused and the old one stays in force."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from pliant_orchestrator.testing import Graph

pytestmark = pytest.mark.graph
ROOT = Path(__file__).resolve().parents[2]


def test_a_gain_set_on_a_running_controller_takes_effect_and_a_rate_is_read_only(graph: Graph) -> None:
    from geometry_msgs.msg import PoseArray
    from rclpy.parameter import Parameter
    from rclpy.parameter_client import AsyncParameterClient
    from sensor_msgs.msg import JointState

    from pliant_core.deformable.config import SIM_PARAMS
    from pliant_core.shape.task import contact_guard
    from pliant_nodes import conversions as cv
    from pliant_orchestrator.scenario import NodeSpec, resolved_parameters
    from pliant_orchestrator.testing import contract_qos, wait_until

    params = ROOT / "config" / "params"
    # u = −kp (p − p_d) alone: no integral, robust term or feed-forward to blur the comparison.
    spec = NodeSpec(name="finger_controller", package="pliant_nodes", executable="finger_controller",
                    params_files=(params / "shape_object.yaml", params / "shape_control.yaml"),
                    parameters={"use_sim_time": False, "ki": 0.0, "kd": 0.0, "rho": 0.0, "feedforward": False,
                                "control_mode": "pi"})
    rest = contact_guard({k: v for k, v in resolved_parameters(spec).items() if k in SIM_PARAMS}).rest
    proc = graph.start(spec)
    commands = graph.collect(JointState, "/fingers/command", contract_qos("finger_command"))
    graph.wait_for_nodes(["/finger_controller"], timeout_s=30)
    states = graph.publisher(JointState, "/fingers/state", contract_qos("finger_state"))
    desired = graph.publisher(PoseArray, "/shape/desired_contacts", contract_qos("shape_desired_contacts"))
    graph.wait_for_subscribers(states)
    graph.wait_for_subscribers(desired)
    offset = np.zeros_like(rest)
    offset[0] = [0.001, 0.0]  # finger 0 is 1 mm short of its desired contact along x
    clock = {"t": 1.0}

    def push() -> None:
        h = cv.header(cv.stamp_from_seconds(clock["t"]), "world")
        clock["t"] += 0.02
        desired.publish(cv.pose_array(rest + offset, h))
        zeros = np.zeros_like(rest)
        states.publish(cv.finger_state(h, rest, zeros, zeros))

    def force_of_finger_0() -> float | None:
        if not commands:
            return None
        _, values, mode = cv.parse_finger_joints(commands[-1], len(rest))
        return float(values[0, 0]) if mode == "force" else None

    def wait_force(expected: float) -> None:
        ok = wait_until(lambda: (push(), (f := force_of_finger_0()) is not None and abs(f - expected) < 1e-9)[1], 20)
        assert ok, f"finger 0's force {force_of_finger_0()!r} N, expected {expected} N\n" + \
            proc.log_path.read_text()[-2000:]

    wait_force(60.0 * 0.001)  # kp 60 N/m (shape_control.yaml) × 1 mm
    with graph.lock:
        client = AsyncParameterClient(graph.node, "/finger_controller")
    assert client.wait_for_services(timeout_sec=15.0)

    def set_params(*prms: Parameter) -> list:
        future = client.set_parameters(list(prms))
        assert wait_until(future.done, 15), "no answer from the parameter service"
        return list(future.result().results)

    [ok] = set_params(Parameter("kp", value=300.0))
    assert ok.successful, ok.reason
    wait_force(300.0 * 0.001)
    assert "parameter kp set to 300.0: in effect now" in proc.log_path.read_text()
    [refused] = set_params(Parameter("control_rate_hz", value=10.0))
    assert not refused.successful and "control_rate_hz" in refused.reason and "read-only" in refused.reason
    [refused] = set_params(Parameter("kp", value=-5.0))  # ROS checks the declared range first
    assert not refused.successful and "kp" in refused.reason and "out of range" in refused.reason
    [refused] = set_params(Parameter("kp", value="stiff"))  # a float parameter takes ints: typed by our rules
    assert not refused.successful and refused.reason.startswith("kp"), refused.reason
    for _ in range(5):
        push()
    wait_force(300.0 * 0.001)  # the refused value left the old one in force
    get = client.get_parameters(["kp", "control_rate_hz"])
    assert wait_until(get.done, 15)
    assert [v.double_value for v in get.result().values] == [300.0, 100.0]
    assert proc.poll() is None
