"""Target-task nodes alone, in their own processes: the simulator places fingers where
fingers/placement says (and refuses a bad placement), a target-mode finger controller
commands only its own finger, only pushes, and goes quiet on garbage or stale input."""

from __future__ import annotations

import numpy as np
import pytest
from geometry_msgs.msg import PointStamped, PoseArray, Vector3Stamped
from sensor_msgs.msg import JointState
from std_msgs.msg import Header, Int32MultiArray

from pliant_core.deformable import disc_mesh
from pliant_core.target_point.task import plan_contacts
from pliant_nodes import conversions as cv
from pliant_orchestrator.scenario import NodeSpec
from pliant_orchestrator.testing import Graph, contract_qos, wait_until

pytestmark = pytest.mark.graph




def test_sim_places_fingers_and_refuses_a_bad_placement(graph: Graph) -> None:
    state = graph.collect(JointState, "/fingers/state", contract_qos("finger_state"))
    proc = graph.start(NodeSpec(name="deformable_sim", package="pliant_nodes", executable="deformable_sim",
                         parameters={"n_fingers": 0, "finger_mode": "pushing", "dt": 0.002, "marker_rate_hz": 0.0}))
    graph.wait_for_nodes(["/deformable_sim"], timeout_s=20)
    place = graph.publisher(Int32MultiArray, "/fingers/placement", contract_qos("finger_placement"))
    graph.wait_for_subscribers(place)
    place.publish(Int32MultiArray(data=[3, 3, 40]))  # a duplicate and an index off the boundary
    place.publish(Int32MultiArray(data=[3, 20, 23]))
    graph.wait_for(state, 1, timeout_s=10)
    pos, _, force = cv.parse_finger_state(state[-1])
    rest = disc_mesh(0.05, 36).boundary[[3, 20, 23]]
    assert pos.shape == (3, 2) and np.abs(pos - rest).max() < 1e-4, "placed at the given points, holding"
    assert np.abs(force).max() < 1e-2
    assert proc.poll() is None, "the bad placement did not stop the simulator"


def test_target_controller_commands_its_finger_pushes_only_and_stops_on_bad_input(graph: Graph) -> None:
    commands = graph.collect(JointState, "/fingers/command", contract_qos("finger_command"))
    ports = graph.collect(Vector3Stamped, "/finger_1/target/port", contract_qos("target_port"))
    proc = graph.start(NodeSpec(name="finger_controller", namespace="finger_1", package="pliant_nodes",
                         executable="target_finger_controller",
                         parameters={"finger": 1, "target_control": "passivity"},
                         remappings={"fingers/command": "/fingers/command", "object/target": "/object/target",
                                     "target/desired": "/target/desired", "target/contacts": "/target/contacts"}))
    graph.wait_for_nodes(["/finger_1/finger_controller"], timeout_s=20)
    mesh = disc_mesh(0.05, 36)
    plan = plan_contacts(mesh.boundary, mesh.inward_normals(), np.zeros(2), np.array([0.012, 0.009]))
    contacts = graph.publisher(PoseArray, "/target/contacts", contract_qos("target_contacts"))
    target = graph.publisher(PointStamped, "/object/target", contract_qos("object_target"))
    desired = graph.publisher(PointStamped, "/target/desired", contract_qos("target_desired"))
    for pub in (contacts, target, desired):
        graph.wait_for_subscribers(pub)
    contacts.publish(cv.contacts_pose_array(plan.points, plan.directions, Header(frame_id="world")))

    def feed(x: np.ndarray) -> None:
        h = cv.header(graph.node.get_clock().now().to_msg(), "world")
        target.publish(cv.point_stamped(x, h))
        desired.publish(cv.point_stamped(np.array([0.005, 0.004]), h))

    def fed_until(count: int, x: np.ndarray) -> bool:
        def more() -> bool:
            feed(x)
            return len(commands) >= count
        return wait_until(more, 15.0, poll_s=0.02)

    assert fed_until(20, np.zeros(2)), "no commands from the controller"
    for msg in commands:
        assert list(msg.name) == ["finger_1/x", "finger_1/y"], "only its own finger"
        f, u = np.asarray(msg.effort), plan.directions[1]
        assert float(f @ u) >= 0.0 and abs(f[0] * u[1] - f[1] * u[0]) < 1e-12, "a push along its direction"
    assert ports and all(p.vector.x >= -1e-9 and p.vector.z >= 0 for p in ports)
    # Garbage: NaN measurements bring no command (and no crash): the controller answers
    # measurements, and a NaN one is refused, so there is silence.
    seen = {"n": len(commands), "since": graph.node.get_clock().now().nanoseconds}

    def quiet_for_half_a_second() -> bool:
        feed(np.array([np.nan, 0.0]))
        now = graph.node.get_clock().now().nanoseconds
        if len(commands) != seen["n"]:
            seen.update(n=len(commands), since=now)
        return now - seen["since"] > 0.5e9

    assert wait_until(quiet_for_half_a_second, 10.0, poll_s=0.02), "NaN / stale target: commands went on"
    assert proc.poll() is None
    assert fed_until(len(commands) + 5, np.zeros(2)), "good input again: commands again"
