"""Composed nodes on one /clock topic share one subscription to it; each still follows sim time."""

from __future__ import annotations

import time

import pytest

rclpy = pytest.importorskip("rclpy")

from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402

from pliant_nodes.runtime import share_clocks  # noqa: E402


def test_nodes_on_one_clock_topic_share_its_subscription_and_all_follow_it(ros_domain: int) -> None:
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=ros_domain)
    try:
        kwargs = {"context": context}
        a, b, c = (Node(n, parameter_overrides=[Parameter("use_sim_time", value=True)], **kwargs,
                        cli_args=args) for n, args in (("a", None), ("b", None),
                                                      ("c", ["--ros-args", "-r", "/clock:=/other/clock"])))
        wall = Node("wall", **kwargs)  # no sim time: nothing to share
        assert share_clocks([a, b, c, wall]) == 1, "b takes a's; c follows another topic"
        assert a.count_subscribers("/clock") == 1 and a.count_subscribers("/other/clock") == 1
        pub = wall.create_publisher(Clock, "/clock", 10)
        executor = SingleThreadedExecutor(context=context)
        for n in (a, b, c, wall):
            executor.add_node(n)
        deadline = time.monotonic() + 10.0
        while time.monotonic() < deadline and b.get_clock().now().nanoseconds != 12_500_000_000:
            pub.publish(Clock(clock=rclpy.time.Time(seconds=12.5).to_msg()))
            executor.spin_once(timeout_sec=0.05)
        assert a.get_clock().now().nanoseconds == 12_500_000_000
        assert b.get_clock().now().nanoseconds == 12_500_000_000, "the sharing node follows /clock"
        assert c.get_clock().now().nanoseconds == 0, "a node on another clock topic is not moved by /clock"
        executor.shutdown()
        for n in (a, b, c, wall):
            n.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)
