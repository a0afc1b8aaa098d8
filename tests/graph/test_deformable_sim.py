"""deformable_sim in its own process: commands from the test process move the object as the
core predicts; bad commands are rejected without a crash; services and /clock work."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import PolygonStamped
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Header

from pliant_core.deformable.config import build_simulator
from pliant_nodes import conversions as cv
from pliant_orchestrator.scenario import NodeSpec
from pliant_orchestrator.testing import Graph, call_trigger, contract_qos, wait_until

pytestmark = pytest.mark.graph
PARAMS = {"real_time_factor": 4.0, "n_fingers": 4, "command_timeout_s": 0.0, "marker_rate_hz": 0.0}
TARGET = [[0.058, 0.0]]




def start_sim(graph: Graph, **extra: object) -> None:
    graph.start(NodeSpec(name="deformable_sim", package="pliant_nodes", executable="deformable_sim",
                         parameters={**PARAMS, **extra}))
    graph.wait_for_nodes(["/deformable_sim"], timeout_s=20)




def test_commands_move_the_boundary_as_the_core_predicts(graph: Graph) -> None:
    boundary = graph.collect(PolygonStamped, "/object/boundary", contract_qos("object_boundary"))
    clock = graph.collect(Clock, "/clock", 10)
    status = graph.collect(DiagnosticStatus, "/sim/status", contract_qos("sim_status"))
    start_sim(graph)
    graph.wait_for(boundary, 3)
    cmd = graph.publisher(JointState, "/fingers/command", contract_qos("finger_command"))
    graph.wait_for_subscribers(cmd)
    cmd.publish(cv.finger_command(Header(), [0], np.asarray(TARGET), mode="position"))
    t_cmd = cv.seconds_from_stamp(clock[-1].clock) if clock else 0.0

    # The same core, in-process, with the same parameters: the steady state must agree.
    core = build_simulator({k: v for k, v in PARAMS.items() if k in ("n_fingers", "command_timeout_s")})
    core.set_position_targets([0], TARGET)
    core.step(round(3.0 / core.cfg.dt))
    expected = core.boundary()

    def settled() -> bool:
        if not boundary or not clock:
            return False
        return cv.seconds_from_stamp(boundary[-1].header.stamp) > t_cmd + 3.0

    assert wait_until(settled, 20.0), "sim time did not advance 3 s after the command"
    got = cv.points_from_polygon(boundary[-1])
    assert got.shape == (36, 2)
    assert np.abs(got[0] - TARGET[0]).max() < 2e-3, "finger 0 pulled its node toward the target"
    assert np.abs(got - expected).max() < 1e-4, "node graph and core agree"
    assert np.abs(got - core.mesh.boundary).max() > 5e-3
    # Time stamps are sim time and /clock runs ahead at about the real-time factor.
    stamps = [cv.seconds_from_stamp(c.clock) for c in clock]
    assert all(b >= a for a, b in itertools.pairwise(stamps))
    graph.wait_for(status, 1, timeout_s=5)
    values = {kv.key: float(kv.value) for kv in status[-1].values}
    assert values["commands_accepted"] >= 1 and values["real_time_factor"] > 1.0


def test_bad_commands_are_rejected_and_the_node_keeps_running(graph: Graph) -> None:
    status = graph.collect(DiagnosticStatus, "/sim/status", contract_qos("sim_status"))
    fingers = graph.collect(JointState, "/fingers/state", contract_qos("finger_state"))
    start_sim(graph)
    cmd = graph.publisher(JointState, "/fingers/command", contract_qos("finger_command"))
    graph.wait_for_subscribers(cmd)
    cmd.publish(cv.finger_command(Header(), [1], np.asarray([[0.0, 0.056]]), mode="position"))
    bad = [
        JointState(name=["finger_1/x", "finger_1/y"], position=[float("nan"), 0.0]),
        JointState(name=["finger_1/x"], position=[0.01]),
        JointState(name=["finger_9/x", "finger_9/y"], position=[0.0, 0.0]),
        JointState(name=["finger_1/x", "finger_1/y"], effort=[500.0, 0.0]),
        JointState(name=["finger_1/x", "finger_1/y"], position=[0.0, 0.5]),
        JointState(name=["finger_1/x", "finger_1/y"], position=[0.0, 0.0], effort=[0.0, 0.0]),
    ]
    for msg in bad:
        cmd.publish(msg)

    def counted() -> bool:
        if not status:
            return False
        v = {kv.key: float(kv.value) for kv in status[-1].values}
        return v["commands_rejected"] == len(bad) and v["commands_accepted"] == 1

    assert wait_until(counted, 15.0), [kv.value for kv in status[-1].values] if status else "no status"
    n = len(fingers)
    graph.wait_for(fingers, n + 5)
    last = fingers[-1]
    y = last.position[last.name.index("finger_1/y")]
    assert abs(y - 0.056) < 2e-3, "finger 1 kept its last safe command"


def test_pause_resume_and_reset_services(graph: Graph) -> None:
    boundary = graph.collect(PolygonStamped, "/object/boundary", contract_qos("object_boundary"))
    start_sim(graph)
    graph.wait_for(boundary, 3)
    assert call_trigger(graph, "/sim/pause").success
    graph.wait_for(boundary, len(boundary) + 3)
    t0 = cv.seconds_from_stamp(boundary[-1].header.stamp)
    graph.wait_for(boundary, len(boundary) + 5)
    assert cv.seconds_from_stamp(boundary[-1].header.stamp) == t0, "paused: sim time frozen"
    assert call_trigger(graph, "/sim/resume").success
    assert wait_until(lambda: cv.seconds_from_stamp(boundary[-1].header.stamp) > t0 + 0.2, 10.0)
    n, before = len(boundary), cv.seconds_from_stamp(boundary[-1].header.stamp)
    res = call_trigger(graph, "/sim/reset")
    assert res.success and "sim time 0" in res.message
    # Some state after the reset is stamped before the last one before it (at 4x real time the
    # new sim time passes t0 within ~50 ms wall: looking at the newest message only raced it).
    assert wait_until(lambda: any(cv.seconds_from_stamp(b.header.stamp) < before for b in boundary[n:]), 10.0)


def test_unstable_dt_stops_the_node_with_the_limit_named(graph: Graph) -> None:
    proc = graph.start(NodeSpec(name="deformable_sim", package="pliant_nodes", executable="deformable_sim",
                                parameters={"dt": 0.02}))
    assert wait_until(lambda: proc.poll() is not None or proc.proc is None, 30.0)
    assert proc.last_exit_code == 2
    log = proc.log_path.read_text()
    assert "is not stable for semi-implicit Euler: it must be <" in log and "Traceback" not in log


def test_fingers_hold_still_while_a_node_not_named_commander_publishes(graph: Graph) -> None:
    boundary = graph.collect(PolygonStamped, "/object/boundary", contract_qos("object_boundary"))
    start_sim(graph, commanders="/finger_controller,/finger_*/finger_controller")
    graph.wait_for(boundary, 3)
    cmd = graph.publisher(JointState, "/fingers/command", contract_qos("finger_command"))
    graph.wait_for_subscribers(cmd)
    me = graph.node.get_fully_qualified_name()
    log = graph.procs[-1].log_path
    for _ in range(20):
        cmd.publish(cv.finger_command(Header(), [0], np.asarray(TARGET), mode="position"))
        wait_until(lambda: False, 0.05)
    assert wait_until(lambda: f"{me} also publish(es) on /fingers/command" in log.read_text(), 5)
    n = len(boundary)
    assert wait_until(lambda: len(boundary) > n + 20, 10)
    rest = build_simulator({"n_fingers": 4}).mesh.boundary
    assert np.abs(cv.points_from_polygon(boundary[-1]) - rest).max() < 1e-6, "a stranger's command never moves it"


def test_sim_services_refuse_every_call_while_a_stranger_has_a_client(graph: Graph) -> None:
    start_sim(graph, service_clients="/pliant_orchestrator", start_paused=True)
    res = call_trigger(graph, "/sim/resume")
    assert not res.success and f"{graph.node.get_fully_qualified_name()} also call(s) /sim/resume" in res.message
    assert "nothing changed" in res.message
    log = graph.procs[-1].log_path
    assert "refused:" in log.read_text()
