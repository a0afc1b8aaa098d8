"""The running graph judged against the contract: what a node opens that the contract does
not say is reported, one sentence each; what agrees passes."""

from __future__ import annotations

import re

import pytest

from pliant_core.contract import load_contract
from pliant_core.errors import ContractError
from pliant_core.graph_audit import Endpoint, audit

C = load_contract()
SIM = ("deformable_sim", "deformable_sim")
Q = C.topic("finger_state").qos  # best effort, volatile
FLIP = {"reliable": "best_effort", "best_effort": "reliable", "volatile": "transient_local",
        "transient_local": "volatile"}


def pub(name: str, type_: str = "sensor_msgs/msg/JointState", node: str = "/deformable_sim",
        aliases: tuple[str, ...] = SIM, rel: str = Q.reliability, dur: str = Q.durability) -> Endpoint:
    return Endpoint("publisher", name, type_, node, aliases, rel, dur)


def test_a_graph_that_keeps_the_contract_has_nothing_to_report() -> None:
    spec = C.topic("finger_state")
    ok = [
        pub("/fingers/state", spec.type, rel=spec.qos.reliability, dur=spec.qos.durability),
        # namespaced copies of relative names, '*' publishers, best-effort listeners of reliable topics
        Endpoint("subscription", "/finger_0/fingers/state", spec.type, "/finger_0/finger_controller",
                 ("finger_controller", "finger_controller"), "best_effort", "volatile"),
        Endpoint("publisher", "/pliant/metrics", "diagnostic_msgs/msg/DiagnosticStatus", "/x/anything", ("anything",),
                 "reliable", "transient_local"),
        Endpoint("subscription", "/clock", "rosgraph_msgs/msg/Clock", "/shape_planner", ("shape_planner",),
                 "best_effort", "volatile"),
        Endpoint("server", "/sim/reset", "std_srvs/srv/Trigger", "/deformable_sim", SIM),
        Endpoint("server", "/deformable_sim/get_parameters", "rcl_interfaces/srv/GetParameters", "/deformable_sim",
                 SIM),
        pub("/rosout", "rcl_interfaces/msg/Log"),
    ]
    assert audit(C, ok) == []


@pytest.mark.parametrize(
    ("endpoint", "message"),
    [
        (pub("/fingers/state", "geometry_msgs/msg/PoseArray"), r"as geometry_msgs/msg/PoseArray; .* is sensor_msgs"),
        (pub("/fingers/state", rel=FLIP[Q.reliability]), rf"with reliability {FLIP[Q.reliability]}; the contract"),
        (pub("/fingers/state", dur=FLIP[Q.durability]), rf"durability {FLIP[Q.durability]}; the contract says"),
        (pub("/fingers/state", node="/lab_arm", aliases=("lab_arm",)),
         r"/lab_arm publishes /fingers/state; the contract lists as its publishers only deformable_sim, finger_driver"),
        (pub("/my/extra", "std_msgs/msg/Header"), r"publishes /my/extra \(std_msgs/msg/Header\), which the contract"),
        (Endpoint("subscription", "/fingers/state", "sensor_msgs/msg/JointState", "/needle_ekf", ("needle_ekf",),
                  "best_effort", "volatile"), r"needle_ekf subscribes to /fingers/state; .* subscriptions only"),
        (Endpoint("subscription", "/fingers/state", "sensor_msgs/msg/JointState", "/shape_planner",
                  ("shape_planner",), "best_effort", "transient_local"), r"asking for transient_local"),
        (Endpoint("subscription", "/fingers/state", "sensor_msgs/msg/JointState", "/shape_planner",
                  ("shape_planner",), "reliable", "volatile"), r"asking for reliable delivery; .* offer best_effort"),
        (Endpoint("server", "/sim/reset", "std_srvs/srv/SetBool", "/deformable_sim", SIM), r"as std_srvs/srv/SetBool"),
        (Endpoint("server", "/needle/estop", "std_srvs/srv/Trigger", "/deformable_sim", SIM),
         r"serves /needle/estop; the contract lists as its servers only needle_actuator"),
        (Endpoint("server", "/secret", "std_srvs/srv/Trigger", "/deformable_sim", SIM), r"which the contract does not"),
    ],
)
def test_each_contradiction_is_named(endpoint: Endpoint, message: str) -> None:
    problems = audit(C, [endpoint, endpoint])
    assert len(problems) == 1, problems
    assert re.search(message, problems[0]), problems[0]


def test_an_endpoint_of_an_unknown_kind_is_refused() -> None:
    with pytest.raises(ContractError, match="kind 'client'"):
        Endpoint("client", "/sim/reset", "std_srvs/srv/Trigger", "/x", ("x",))
