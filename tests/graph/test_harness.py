"""The graph harness itself: a node process seen from the test process over DDS."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from pliant_orchestrator.scenario import NodeSpec
from pliant_orchestrator.testing import Graph, exclusive_domain_id, run_pliant

pytestmark = pytest.mark.graph
ROOT = Path(__file__).resolve().parents[2]


def test_harness_collects_heartbeats_from_a_node_process(graph: Graph) -> None:
    from std_msgs.msg import Header

    beats = graph.collect(Header, "/h/probe/heartbeat")
    graph.start(NodeSpec(name="probe", package="pliant_nodes", executable="pliant_probe", namespace="h",
                         parameters={"rate_hz": 50.0}))
    graph.wait_for_nodes(["/h/probe"])
    graph.wait_for(beats, count=5)
    seq = [int(m.frame_id) for m in beats[:5]]
    assert seq == sorted(seq) and len(set(seq)) == 5


def test_domain_ids_are_exclusive_across_holders() -> None:
    with exclusive_domain_id() as a, exclusive_domain_id() as b:
        assert a != b
        code = "from pliant_orchestrator.testing import exclusive_domain_id\nwith exclusive_domain_id() as d: print(d)"
        out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
        assert int(out) not in (a, b)


def test_doctor_reports_a_working_loopback(ros_domain: int) -> None:
    result = run_pliant(["doctor", "--domain-id", str(ros_domain)], timeout=60)
    assert result.returncode == 0, result.stdout + result.stderr
    assert "RMW              : rmw_fastrtps_cpp" in result.stdout
    assert f"ROS_DOMAIN_ID    : {ros_domain}" in result.stdout
    assert "loopback pub/sub : OK" in result.stdout
