"""finger_driver with its sim backend in its own process: commands move the fingers, bad
commands are refused whole (and counted in the log) while it runs, a timeout holds them."""

from __future__ import annotations

import numpy as np
import pytest
from sensor_msgs.msg import JointState
from std_msgs.msg import Header

from pliant_drivers.interfaces import FingerBackend
from pliant_drivers.registry import load
from pliant_nodes import conversions as cv
from pliant_orchestrator.scenario import NodeSpec
from pliant_orchestrator.testing import Graph, contract_qos, wait_until


def test_sim_finger_backend_satisfies_the_protocol_and_servos() -> None:
    dev = load("finger", "sim", {"n_fingers": 2})
    assert isinstance(dev, FingerBackend) and dev.n_fingers == 2
    dev.enable()
    start = dev.step(0.0).positions
    dev.command([1], np.add(start[1:], [[0.01, 0.0]]), "position")
    for _ in range(400):
        r = dev.step(0.005)
    assert np.abs(r.positions[1] - start[1] - [0.01, 0.0]).max() < 1e-3 and np.allclose(r.positions[0], start[0])


@pytest.mark.graph
def test_finger_driver_moves_refuses_bad_commands_and_holds_on_timeout(graph: Graph) -> None:
    state = graph.collect(JointState, "/fingers/state", contract_qos("finger_state"))
    proc = graph.start(NodeSpec(name="finger_driver", package="pliant_nodes", executable="finger_driver",
                                parameters={"n_fingers": 3, "command_timeout_s": 0.3}))
    graph.wait_for(state, 1, timeout_s=20)
    start, _, _ = cv.parse_finger_state(state[0])
    cmd = graph.publisher(JointState, "/fingers/command", contract_qos("finger_command"))
    graph.wait_for_subscribers(cmd)
    goal = start[0] + [0.0, 0.01]

    def there() -> bool:
        cmd.publish(cv.finger_command(Header(), [0], goal[None, :], mode="position"))
        pos, _, _ = cv.parse_finger_state(state[-1])
        return bool(np.abs(pos[0] - goal).max() < 5e-4)

    assert wait_until(there, 15), "finger 0 reaches its target"
    for bad in (np.array([[np.nan, 0.0]]), np.add(start[:1], [[1.0, 0.0]])):  # NaN; beyond reach
        cmd.publish(cv.finger_command(Header(), [0], bad, mode="position"))
    cmd.publish(cv.finger_command(Header(), [1], np.array([[50.0, 0.0]]), mode="force"))  # beyond the limit

    def held() -> bool:
        _, vel, _ = cv.parse_finger_state(state[-1])
        return bool(np.abs(vel).max() < 1e-4)

    assert wait_until(held, 10), "no command for 0.3 s: the fingers hold"
    pos, _, _ = cv.parse_finger_state(state[-1])
    assert np.abs(pos[0] - goal).max() < 1e-3 and np.allclose(pos[1:], start[1:], atol=1e-6), "bad commands ignored"
    assert proc.poll() is None
    assert "rejected finger command" in proc.log_path.read_text()
