"""A judge that matches the truth late still gets it from the start; the tracker asks for none.

A loaded run's `needle_monitor` matched the actuator's `needle/tip_truth` 2.6 s after the
needle began to move: 178 estimates had no truth to be judged against. The contract keeps the
last 10 s of the truth for late subscribers (transient local, depth 1000); the tracker samples
the truth as it is now and subscribes volatile.
"""

from __future__ import annotations

import time

import pytest

rclpy = pytest.importorskip("rclpy")

from geometry_msgs.msg import PoseStamped  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.node import Node  # noqa: E402

from pliant_nodes.interfaces import publisher, subscription  # noqa: E402


def test_a_late_subscriber_gets_the_truth_from_the_start_and_a_volatile_one_only_what_follows(
        ros_domain: int) -> None:
    contexts = [rclpy.Context(), rclpy.Context()]  # two participants, as two processes are
    for c in contexts:
        rclpy.init(context=c, domain_id=ros_domain)
    executor = SingleThreadedExecutor(context=contexts[1])
    try:
        actuator = Node("truth_source", context=contexts[0])
        pub = publisher(actuator, "needle_tip_truth")
        sent = 300  # 3 s of truth at 100 Hz, all before anyone listens
        for i in range(sent):
            msg = PoseStamped()
            msg.header.stamp.nanosec = i * 10_000_000 % 1_000_000_000
            msg.header.stamp.sec = i // 100
            msg.header.frame_id = "world"
            msg.pose.position.z = i * 1e-4
            pub.publish(msg)
        late = Node("late_judge", context=contexts[1])
        got: dict[str, list[float]] = {"history": [], "volatile": []}
        subs = [subscription(late, "needle_tip_truth", lambda m: got["history"].append(m.pose.position.z)),
                subscription(late, "needle_tip_truth", lambda m: got["volatile"].append(m.pose.position.z),
                             volatile=True)]
        executor.add_node(late)
        deadline = time.monotonic() + 20.0
        while time.monotonic() < deadline and (len(got["history"]) < sent or pub.get_subscription_count() < 2):
            executor.spin_once(timeout_sec=0.05)
        assert len(subs) == 2 and pub.get_subscription_count() == 2
        assert got["history"] == pytest.approx([i * 1e-4 for i in range(sent)]), "every sample, in order"
        assert got["volatile"] == [], "a volatile subscriber gets none of the kept samples"
        msg.pose.position.z = 1.0
        pub.publish(msg)
        deadline = time.monotonic() + 10.0
        while time.monotonic() < deadline and (len(got["volatile"]) < 1 or len(got["history"]) < sent + 1):
            executor.spin_once(timeout_sec=0.05)
        assert got["volatile"] == [1.0] and got["history"][-1] == 1.0, "both get what follows"
        executor.shutdown()
        late.destroy_node()
        actuator.destroy_node()
    finally:
        for c in contexts:
            rclpy.try_shutdown(context=c)
