"""needle_actuator with backend serial, end to end against the emulated device on a
pseudo-terminal: commands move it; a fault stops the axes, latches the e-stop, is reported on
the status topic, and the node keeps running; after the fault clears, reset restores it."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest
from diagnostic_msgs.msg import DiagnosticStatus
from emulator import ActuatorEmulator
from sensor_msgs.msg import JointState
from std_msgs.msg import Header

from pliant_nodes import conversions as cv
from pliant_orchestrator.scenario import NodeSpec
from pliant_orchestrator.testing import Graph, call_trigger, contract_qos, run_cli, wait_until

pytestmark = pytest.mark.graph


@pytest.fixture
def device() -> Iterator[ActuatorEmulator]:
    emu = ActuatorEmulator()
    yield emu
    emu.close()


def test_serial_backend_moves_and_a_fault_stops_it_without_a_crash(graph: Graph, device: ActuatorEmulator) -> None:
    joints = graph.collect(JointState, "/needle/joint_states", contract_qos("needle_joint_states"))
    status = graph.collect(DiagnosticStatus, "/needle/actuator_status", contract_qos("needle_actuator_status"))
    # The emulator is a thread of this test process, which also spins the listener and
    # publishes the commands: with two busy loops on two cores its reply to the first V once
    # took longer than 0.2 s (1 of 10 loaded runs; the device latched a fault and every command
    # after was refused). It gets 0.5 s, as in the scenario test below; the timeout itself is
    # tested against the emulator staying silent (test_serial_actuator.py).
    proc = graph.start(NodeSpec(name="needle_actuator", package="pliant_nodes", executable="needle_actuator",
                                parameters={"backend": "serial", "serial_port": device.path, "publish_clock": False,
                                            "rate_hz": 50.0, "publish_rate_hz": 25.0, "reply_timeout_s": 0.5}))
    graph.wait_for(joints, 1, timeout_s=20)
    assert device.commands[:2] == ["DIS", "EN"], "enabled after configuration, from rest"
    cmd = graph.publisher(JointState, "/needle/command", contract_qos("needle_command"))
    graph.wait_for_subscribers(cmd)

    def moving() -> bool:
        cmd.publish(cv.needle_joints(Header(), [0.005, 0.0]))
        return bool(joints) and joints[-1].position[0] > 0.0005

    assert wait_until(moving, 15), "the device's position comes back as joint states"
    device.mode = "fault"
    assert wait_until(lambda: bool(status) and "device fault" in status[-1].message, 10)
    assert status[-1].level == DiagnosticStatus.ERROR and "FAULT:E42" in status[-1].message
    assert device.v == 0.0 and not device.enabled, "stopped and disabled on the fault"
    assert proc.poll() is None, "the node keeps running"
    device.mode = "normal"
    assert call_trigger(graph, "/needle/reset_estop").success
    n = len(device.commands)
    assert wait_until(lambda: (cmd.publish(cv.needle_joints(Header(), [0.002, 0.0])), device.v > 0)[1], 10)
    assert len(device.commands) > n


@pytest.mark.slow
def test_needle_scenario_runs_unchanged_on_the_emulated_serial_actuator(device: ActuatorEmulator, tmp_path: Path,
                                                                        ros_domain: int) -> None:
    code, summary, out = run_cli(
        "run", "needle_insertion", "--quiet", "--domain-id", str(ros_domain), "--run-dir", str(tmp_path / "run"),
        "--duration", "6", "--no-expect", "--set", "needle_actuator.backend=serial",
        "--set", f"needle_actuator.serial_port={device.path}", "--set", "needle_actuator.rate_hz=50.0",
        # The emulator is a Python thread of this process and the node is starting beside five
        # others: with two busy loops on two cores the first reply once took more than the 50 ms
        # a real stage is given (DIS at enable: "no reply within the timeout"). Timeouts
        # themselves are tested against the emulator staying silent.
        "--set", "needle_actuator.reply_timeout_s=0.5",
        "--set", "needle_actuator.publish_rate_hz=25.0", "--set", "magnetic_tracker.backend=ndi",
        "--set", "magnetic_tracker.tracker_type=dummy")
    assert code == 0, out[-3000:]
    assert all(n["exit_code"] == 0 for n in summary["nodes"].values()), summary["nodes"]
    assert summary["contract"]["violations"] == [], "real backends, the same topics"
    assert device.commands[:2] == ["DIS", "EN"] and "Q" in device.commands, "the graph drove the device"
    assert device.commands[-2:] == ["V 0 0", "DIS"], "stopped and disabled at shutdown"
    assert summary["metrics"]["insertion_length_m"] == 0.0, "no tracker data: no motion"
