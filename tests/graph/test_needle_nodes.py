"""Needle nodes alone, in their own processes: the actuator refuses NaN and absurd speeds,
latches its e-stop and rests on a command timeout; the controller never moves on a NaN or
unreachable target and judges an estimate's age by the actuator's time; the ndi tracker backend runs in dummy mode;
the EKF reports stale tracker data."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import PointStamped, PoseStamped, PoseWithCovarianceStamped
from sensor_msgs.msg import JointState
from std_msgs.msg import Header

from pliant_nodes import conversions as cv
from pliant_orchestrator.scenario import NodeSpec
from pliant_orchestrator.testing import Graph, call_trigger, contract_qos, wait_until

pytestmark = pytest.mark.graph




def node(name: str, **parameters: object) -> NodeSpec:
    return NodeSpec(name=name, package="pliant_nodes", executable=name, parameters=dict(parameters))




def test_actuator_refuses_nan_latches_estop_and_rests_on_timeout(graph: Graph) -> None:
    joints = graph.collect(JointState, "/needle/joint_states", contract_qos("needle_joint_states"))
    proc = graph.start(node("needle_actuator", publish_clock=False, command_timeout_s=0.3))
    graph.wait_for(joints, 1, timeout_s=20)
    cmd = graph.publisher(JointState, "/needle/command", contract_qos("needle_command"))
    graph.wait_for_subscribers(cmd)

    def speed() -> float:
        return float(joints[-1].velocity[0])

    def send(u1: float, u2: float = 0.0) -> None:
        cmd.publish(cv.needle_joints(Header(), [u1, u2]))

    assert wait_until(lambda: (send(0.05), speed() > 0.009)[1], 10), "moves, at most at its speed limit"
    assert speed() <= 0.01 + 1e-12
    assert wait_until(lambda: speed() == 0.0, 5), "no command for 0.3 s: at rest"
    send(float("nan"))
    assert not wait_until(lambda: speed() != 0.0, 0.5), "NaN never moves it"
    for garbage in (1e300, -1e300, 0.5):  # beyond 10x the 0.01 m/s limit: refused, not clamped
        assert not wait_until(lambda g=garbage: (send(g), speed() != 0.0)[1], 0.5), f"{garbage} never moves it"
    assert call_trigger(graph, "/needle/estop").success
    assert not wait_until(lambda: (send(0.005), speed() != 0.0)[1], 1.0), "e-stop latches"
    assert call_trigger(graph, "/needle/reset_estop").success
    assert wait_until(lambda: (send(0.005), speed() > 0.0)[1], 5), "after reset it moves again"
    assert proc.poll() is None


def test_controller_does_not_move_on_nan_or_unreachable_targets(graph: Graph) -> None:
    commands = graph.collect(JointState, "/needle/command", contract_qos("needle_command"))
    status = graph.collect(DiagnosticStatus, "/pliant/run_status", contract_qos("run_status"))
    proc = graph.start(node("needle_controller"))
    graph.wait_for_nodes(["/needle_controller"], timeout_s=20)
    est = graph.publisher(PoseWithCovarianceStamped, "/needle/estimate", contract_qos("needle_estimate"))
    target = graph.publisher(PointStamped, "/needle/target", contract_qos("needle_target"))
    graph.wait_for_subscribers(est)
    graph.wait_for_subscribers(target)

    def feed(p: list[float]) -> None:
        h = cv.header(graph.node.get_clock().now().to_msg(), "world")
        est.publish(cv.estimate_msg(np.eye(4), np.eye(6) * 1e-8, h))
        msg = PointStamped(header=h)
        msg.point.x, msg.point.y, msg.point.z = p
        target.publish(msg)

    n0 = len(commands)
    assert wait_until(lambda: (feed([float("nan"), 0.0, 0.08]), len(commands) > n0 + 20)[1], 10)
    assert all(c.velocity[0] == 0.0 and c.velocity[1] == 0.0 for c in commands), "NaN target: no motion"
    n0 = len(commands)
    assert wait_until(lambda: (feed([0.0, 0.0, 1e300]), len(commands) > n0 + 20)[1], 10)
    assert all(c.velocity[0] == 0.0 and c.velocity[1] == 0.0 for c in commands), "1e300 target: no motion"
    # (the NaN target's error line throttles the same call site for 2 s)
    assert wait_until(lambda: (feed([0.0, 0.0, 1e300]), "farther than 1 m" in proc.log_path.read_text())[1], 10)
    assert proc.poll() is None
    # 50 mm to the side at 20 mm depth needs far more curvature than the needle has.
    assert wait_until(lambda: (feed([0.05, 0.0, 0.02]), bool(status))[1], 10)
    assert status[-1].level == DiagnosticStatus.ERROR and "unreachable" in status[-1].message
    assert all(c.velocity[0] == 0.0 for c in commands), "unreachable: no motion"
    assert proc.poll() is None


def test_ndi_dummy_backend_and_stale_tracker_data(graph: Graph, tmp_path: Path) -> None:
    rom = tmp_path / "needle_tool.rom"
    rom.write_bytes(b"")
    status = graph.collect(DiagnosticStatus, "/tracker/status", contract_qos("tracker_status"))
    diag = graph.collect(DiagnosticStatus, "/needle/ekf_diagnostics", contract_qos("needle_ekf_diagnostics"))
    graph.start(node("magnetic_tracker", backend="ndi", tracker_type="dummy", romfiles=str(rom)))
    graph.start(node("needle_ekf"))
    graph.wait_for(status, 5, timeout_s=20)
    assert all(s.level == DiagnosticStatus.WARN for s in status), "dummy tools are never visible"
    frames = [int({kv.key: kv.value for kv in s.values}["frame_number"]) for s in status[:5]]
    assert frames == sorted(frames)
    joints = graph.publisher(JointState, "/needle/joint_states", contract_qos("needle_joint_states"))
    graph.wait_for_subscribers(joints)

    def stale() -> bool:
        h = cv.header(graph.node.get_clock().now().to_msg(), "")
        joints.publish(cv.needle_joints(h, [0.0, 0.0], [0.0, 0.0]))
        return bool(diag) and diag[-1].level == DiagnosticStatus.WARN and "stale" in diag[-1].message

    estimates = graph.collect(PoseWithCovarianceStamped, "/needle/estimate", contract_qos("needle_estimate"))
    assert wait_until(stale, 10.0), "no tracker pose: the EKF says the data is stale"
    n = len(estimates)
    for _ in range(10):
        stale()
        wait_until(lambda: False, 0.05)
    assert len(estimates) == n, "stale: no estimate, so no controller moves the needle on it"


def test_ekf_waits_for_the_joint_states_up_to_a_measurement(graph: Graph) -> None:
    """A tracker pose that overtakes the joint states covering its capture time waits for them
    (the encoders' increments, not the reported speed, give the motion in between); one whose
    joint states stop is filtered after input_wait_s (wall time) with the last known speeds."""
    estimates = graph.collect(PoseWithCovarianceStamped, "/needle/estimate", contract_qos("needle_estimate"))
    # confirm_after 1: this is about the input wait; the track confirmation has its own tests.
    graph.start(node("needle_ekf", input_wait_s=1.0, q_position=1e-6, q_angle=1e-4, initial_position_std=1e-4,
                     confirm_after=1))
    joints = graph.publisher(JointState, "/needle/joint_states", contract_qos("needle_joint_states"))
    poses = graph.publisher(PoseStamped, "/tracker/pose", contract_qos("tracker_pose"))
    graph.wait_for_subscribers(joints)
    graph.wait_for_subscribers(poses)
    t0 = graph.node.get_clock().now().nanoseconds * 1e-9

    def joint(t: float, depth: float) -> None:  # the reported speed is 0: only the encoder moved
        joints.publish(cv.needle_joints(cv.header(cv.stamp_from_seconds(t), ""), [0.0, 0.0], [depth, 0.0]))

    def pose(t: float, z: float) -> None:
        g = np.eye(4)
        g[2, 3] = z
        poses.publish(cv.pose_stamped(g, cv.header(cv.stamp_from_seconds(t), "world")))

    joint(t0, 0.0)
    pose(t0 + 0.1, 0.001)  # 1 mm deep at t0 + 0.1 s: 10 mm/s by the encoder, below
    assert not wait_until(lambda: bool(estimates), 0.3), "waits for the joint states up to t0 + 0.1 s"
    joint(t0 + 0.2, 0.002)
    graph.wait_for(estimates, 1, timeout_s=5)
    first = estimates[0]
    assert abs(cv.seconds_from_stamp(first.header.stamp) - (t0 + 0.1)) < 1e-6
    assert first.pose.pose.position.z == pytest.approx(0.001, abs=5e-5), "predicted 1 mm, measured 1 mm"
    n = len(estimates)
    pose(t0 + 0.3, 0.003)  # no joint state covers it, ever
    assert wait_until(lambda: any(abs(cv.seconds_from_stamp(e.header.stamp) - (t0 + 0.3)) < 1e-6
                                  for e in estimates[n:]), 5), "filtered after input_wait_s anyway"


def test_controller_judges_an_estimate_by_the_actuator_time_and_stops_when_estimates_stop(graph: Graph) -> None:
    commands = graph.collect(JointState, "/needle/command", contract_qos("needle_command"))
    proc = graph.start(node("needle_controller", stale_timeout_s=0.3))
    graph.wait_for_nodes(["/needle_controller"], timeout_s=20)
    est = graph.publisher(PoseWithCovarianceStamped, "/needle/estimate", contract_qos("needle_estimate"))
    target = graph.publisher(PointStamped, "/needle/target", contract_qos("needle_target"))
    joints = graph.publisher(JointState, "/needle/joint_states", contract_qos("needle_joint_states"))
    for pub in (est, target, joints):
        graph.wait_for_subscribers(pub)
    lag = {"s": 2.0}  # a backlog: the data are 2 s behind the node clock, estimates and joints alike

    def feed(estimate: bool = True) -> None:
        t = graph.node.get_clock().now().nanoseconds * 1e-9 - lag["s"]
        h = cv.header(cv.stamp_from_seconds(t), "world")
        if estimate:
            est.publish(cv.estimate_msg(np.eye(4), np.eye(6) * 1e-8, h))
        msg = PointStamped(header=h)
        msg.point.z = 0.08  # straight ahead, 80 mm deep
        target.publish(msg)
        joints.publish(cv.needle_joints(h, [0.0, 0.0], positions=[0.0, 0.0]))

    def moving() -> bool:
        return bool(commands) and commands[-1].velocity[0] > 0.0

    assert wait_until(lambda: (feed(), moving())[1], 15), "2 s behind the clock but fresh by the data: it inserts"
    assert wait_until(lambda: (feed(estimate=False), not moving())[1], 5), "estimates stopped: the needle stops"
    n = len(commands)
    assert wait_until(lambda: (feed(estimate=False), len(commands) > n + 10)[1], 5)
    assert all(c.velocity[0] == 0.0 and c.velocity[1] == 0.0 for c in commands[n:]), "and stays stopped"
    assert proc.poll() is None


def test_a_negative_clock_and_a_far_future_stamp_are_ignored(graph: Graph) -> None:
    """A /clock that is no time used to end every sim-time node (rclpy raises in its time
    source); a joint state stamped 2^31 s ahead made the controller wait it out, stopped."""
    from rosgraph_msgs.msg import Clock

    proc = graph.start(node("needle_controller", use_sim_time=True))
    graph.wait_for_nodes(["/needle_controller"], timeout_s=20)
    clock = graph.publisher(Clock, "/clock", 10)
    joints = graph.publisher(JointState, "/needle/joint_states", contract_qos("needle_joint_states"))
    graph.wait_for_subscribers(clock)
    graph.wait_for_subscribers(joints)
    commands = graph.collect(JointState, "/needle/command", contract_qos("needle_command"))
    t = {"s": 10.0}

    def tick() -> bool:  # the controller's commands carry its clock: see that it follows /clock
        t["s"] += 0.01
        clock.publish(Clock(clock=cv.stamp_from_seconds(t["s"])))
        return bool(commands) and cv.seconds_from_stamp(commands[-1].header.stamp) >= 10.0

    assert wait_until(tick, 20), "the controller's clock follows /clock"
    bad = Clock()
    bad.clock.sec = -5
    # /clock is best effort with depth 1: the bad one alone, so it is the one taken
    assert wait_until(lambda: (clock.publish(bad), "ignored /clock -5 s" in proc.log_path.read_text())[1], 15)
    far = cv.header(cv.stamp_from_seconds(2147483061.77), "")
    assert wait_until(lambda: (joints.publish(cv.needle_joints(far, [0.003, 0.0], [0.01, 0.0])),
                               "ignored joint state: stamp 2.147" in proc.log_path.read_text())[1], 15)
    # One /clock 1e6 s ahead once moved the node's clock there (every estimate then looked stale):
    # a jump is ignored, and the clock goes on from where it was.
    jump = Clock(clock=cv.stamp_from_seconds(t["s"] + 1e6))
    assert wait_until(lambda: (clock.publish(jump), "ignored /clock 1000" in proc.log_path.read_text())[1], 15)
    n = len(commands)
    assert wait_until(lambda: tick() and len(commands) > n + 3, 10)
    assert cv.seconds_from_stamp(commands[-1].header.stamp) < t["s"] + 1.0, "the jump was not taken"
    assert proc.poll() is None, "still running"
    assert "Traceback" not in proc.log_path.read_text()


def test_ekf_fuses_only_poses_in_the_contract_frame(graph: Graph) -> None:
    estimates = graph.collect(PoseWithCovarianceStamped, "/needle/estimate", contract_qos("needle_estimate"))
    proc = graph.start(node("needle_ekf", confirm_after=1, input_wait_s=0.2))
    joints = graph.publisher(JointState, "/needle/joint_states", contract_qos("needle_joint_states"))
    poses = graph.publisher(PoseStamped, "/tracker/pose", contract_qos("tracker_pose"))
    graph.wait_for_subscribers(joints)
    graph.wait_for_subscribers(poses)
    t0 = graph.node.get_clock().now().nanoseconds * 1e-9
    joints.publish(cv.needle_joints(cv.header(cv.stamp_from_seconds(t0), ""), [0.0, 0.0], [0.0, 0.0]))
    for k in range(10):
        poses.publish(cv.pose_stamped(np.eye(4), cv.header(cv.stamp_from_seconds(t0 + 0.01 * k), "map")))
    assert wait_until(lambda: "frame 'map', the contract says 'world'" in proc.log_path.read_text(), 10)
    assert not estimates, "a pose in another frame is never fused"
    poses.publish(cv.pose_stamped(np.eye(4), cv.header(cv.stamp_from_seconds(t0 + 0.2), "world")))
    graph.wait_for(estimates, 1, timeout_s=10)


def test_actuator_holds_still_while_a_foreign_node_publishes_commands(graph: Graph) -> None:
    joints = graph.collect(JointState, "/needle/joint_states", contract_qos("needle_joint_states"))
    status = graph.collect(DiagnosticStatus, "/needle/actuator_status", contract_qos("needle_actuator_status"))
    proc = graph.start(node("needle_actuator", publish_clock=False, commanders="/needle_controller"))
    graph.wait_for(joints, 1, timeout_s=20)
    cmd = graph.publisher(JointState, "/needle/command", contract_qos("needle_command"))
    graph.wait_for_subscribers(cmd)
    me = graph.node.get_fully_qualified_name()
    for _ in range(40):
        cmd.publish(cv.needle_joints(Header(), [0.005, 0.0]))
        wait_until(lambda: False, 0.025)
    assert all(float(j.velocity[0]) == 0.0 for j in joints), "a command from a node not named commander never moves it"
    assert wait_until(lambda: f"{me} also publish(es) on /needle/command" in proc.log_path.read_text(), 5)
    assert wait_until(lambda: bool(status) and me in status[-1].message and status[-1].level == DiagnosticStatus.ERROR,
                      5)
