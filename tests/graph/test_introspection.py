"""``scripts/pliant topic|node|param`` against live nodes in their own processes: output
shaped like the ros2 CLI's, a gain set on a running controller, a read-only parameter and
bad values refused with the reason, clear errors for what is not there."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from pliant_orchestrator.scenario import NodeSpec
from pliant_orchestrator.testing import Graph, run_pliant

pytestmark = pytest.mark.graph
ROOT = Path(__file__).resolve().parents[2]


def pliant(graph: Graph, *args: str) -> tuple[int, str, str]:
    res = run_pliant([*args, "--domain-id", str(graph.domain_id)], timeout=120)
    return res.returncode, res.stdout, res.stderr


def test_topic_node_and_param_commands_on_a_live_graph(graph: Graph) -> None:
    params = ROOT / "config" / "params"
    graph.start(NodeSpec(name="pliant_probe", package="pliant_nodes", executable="pliant_probe",
                         parameters={"rate_hz": 50.0}))
    graph.start(NodeSpec(name="finger_controller", package="pliant_nodes", executable="finger_controller",
                         params_files=(params / "shape_object.yaml", params / "shape_control.yaml"),
                         parameters={"use_sim_time": False}))
    graph.wait_for_nodes(["/pliant_probe", "/finger_controller"], timeout_s=60)

    # A fresh participant learns a busy graph over seconds (two busy loops beside: 2 s once missed a node).
    code, out, err = pliant(graph, "topic", "list", "-t", "--spin-time", "4")
    assert code == 0, err
    assert "/probe/heartbeat [std_msgs/msg/Header]" in out.splitlines()
    assert "/fingers/command [sensor_msgs/msg/JointState]" in out.splitlines()

    code, out, err = pliant(graph, "topic", "info", "/probe/heartbeat", "-v", "--spin-time", "0.5")
    assert code == 0, err
    assert out.startswith("Type: std_msgs/msg/Header") and "Publisher count: 1" in out
    assert "Node name: pliant_probe" in out and "Reliability: RELIABLE" in out

    code, out, err = pliant(graph, "topic", "echo", "/probe/heartbeat", "--once", "--spin-time", "0.5")
    assert code == 0, err
    doc = yaml.safe_load(out.split("---")[0])
    assert set(doc) == {"stamp", "frame_id"} and int(doc["frame_id"]) >= 0 and doc["stamp"]["sec"] > 0
    code, out, err = pliant(graph, "topic", "echo", "/probe/heartbeat", "--count", "3", "--field", "frame_id",
                            "--spin-time", "0.5")
    beats = [int(b.strip()) for b in out.split("---") if b.strip()]
    assert code == 0 and len(beats) == 3 and beats == sorted(beats), (out, err)

    code, out, err = pliant(graph, "topic", "hz", "/probe/heartbeat", "--duration", "3", "--spin-time", "0.5")
    assert code == 0, err
    rates = [float(line.split(":")[1]) for line in out.splitlines() if line.startswith("average rate:")]
    assert rates and 30.0 < rates[-1] < 70.0, out  # 50 Hz, on a loaded machine
    assert "min:" in out and "max:" in out and "std dev:" in out and "window:" in out

    code, out, err = pliant(graph, "node", "list", "--spin-time", "4")
    assert code == 0, err
    assert {"/pliant_probe", "/finger_controller"} <= set(out.split()) and "_pliant_cli" not in out
    code, out, err = pliant(graph, "node", "info", "/pliant_probe", "--spin-time", "0.5")
    assert code == 0 and out.startswith("/pliant_probe\n  Subscribers:"), out + err
    assert "    /probe/heartbeat: std_msgs/msg/Header" in out.split("  Publishers:")[1].split("  Service Servers:")[0]

    code, out, err = pliant(graph, "param", "get", "/finger_controller", "kp", "--spin-time", "0.5")
    assert (code, out.strip()) == (0, "Double value is: 60.0"), err
    code, out, err = pliant(graph, "param", "set", "/finger_controller", "kp", "30", "--spin-time", "0.5")
    assert (code, out.strip()) == (0, "Set parameter successful"), err
    code, out, _ = pliant(graph, "param", "set", "/finger_controller", "control_rate_hz", "50", "--spin-time", "0.5")
    assert code == 1 and "Setting parameter failed" in out and "read-only" in out, out
    code, out, _ = pliant(graph, "param", "set", "/finger_controller", "kp", "-5", "--spin-time", "0.5")
    assert code == 1 and "out of range" in out, out
    code, out, _ = pliant(graph, "param", "get", "/finger_controller", "kp", "--spin-time", "0.5")
    assert out.strip() == "Double value is: 30.0"  # the set one landed, the refused ones did not
    code, out, err = pliant(graph, "param", "describe", "/finger_controller", "kp", "--spin-time", "0.5")
    assert code == 0, err
    assert "Parameter name: kp\n  Type: double\n  Description: position gain, N/m" in out
    assert "Min value: 0.0" in out and "Read only" not in out
    code, out, _ = pliant(graph, "param", "list", "/finger_controller", "--spin-time", "0.5")
    assert code == 0 and "  kp" in out.splitlines() and "  use_sim_time" in out.splitlines()

    for args, says in ((("topic", "info", "/no/such/topic"), "is not in the graph"),
                       (("param", "get", "/finger_controller", "no_such_param"), "has no parameter 'no_such_param'"),
                       (("param", "get", "/no_such_node", "kp", "--timeout", "1"), "offers no parameter services")):
        code, out, err = pliant(graph, *args, "--spin-time", "0.2")
        assert code == 2 and says in err, (args, out, err)
