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


def test_periodic_work_on_sim_time_follows_clock_on_the_events_executor(ros_domain: int) -> None:
    """Sim-time periodic work is run from /clock (the EventsExecutor's own timers do not follow
    sim time): both composed nodes, one of them on the other's clock subscription, tick at their
    rate of sim time; a cancelled one and a destroyed node's stop; on wall time it is a timer."""
    from rclpy.experimental import EventsExecutor
    from rclpy.timer import Timer

    from pliant_nodes.runtime import PliantNode

    context = rclpy.Context()
    rclpy.init(context=context, domain_id=ros_domain)
    try:
        sim = [Parameter("use_sim_time", value=True)]
        a, b = (PliantNode(n, context=context, parameter_overrides=sim) for n in ("pa", "pb"))
        wall = PliantNode("pwall", context=context)
        calls: dict[str, list[int]] = {"a": [], "b": [], "cancelled": []}
        a.create_periodic(0.1, lambda: calls["a"].append(a.get_clock().now().nanoseconds))
        b.create_periodic(0.025, lambda: calls["b"].append(b.get_clock().now().nanoseconds))
        b.create_periodic(0.1, lambda: calls["cancelled"].append(0)).cancel()
        assert isinstance(wall.create_periodic(10.0, lambda: None), Timer)
        assert share_clocks([a, b, wall]) == 1
        pub = wall.create_publisher(Clock, "/clock", 100)
        executor = EventsExecutor(context=context)
        for n in (a, b, wall):
            executor.add_node(n)
        deadline = time.monotonic() + 20.0
        step = 0
        while time.monotonic() < deadline and b.get_clock().now().nanoseconds < 2_000_000_000:
            if a.count_subscribers("/clock") >= 1:
                step += 1
                pub.publish(Clock(clock=rclpy.time.Time(nanoseconds=step * 10_000_000).to_msg()))
            executor.spin_once(timeout_sec=0.005)
        assert b.get_clock().now().nanoseconds >= 2_000_000_000, "the clock did not get through"
        first = min(calls["a"] + calls["b"])
        span_s = (2_000_000_000 - first) * 1e-9
        assert len(calls["a"]) == pytest.approx(span_s / 0.1, abs=2), calls["a"]
        assert len(calls["b"]) == pytest.approx(span_s / 0.025, abs=3), len(calls["b"])
        assert len(set(calls["b"])) == len(calls["b"]), "never twice on one clock step"
        assert calls["cancelled"] == []
        n_a = len(calls["a"])
        a.destroy_node()
        for _ in range(30):
            step += 1
            pub.publish(Clock(clock=rclpy.time.Time(nanoseconds=step * 10_000_000).to_msg()))
            executor.spin_once(timeout_sec=0.005)
        assert len(calls["a"]) == n_a, "a destroyed node's work still ran"
        executor.shutdown()
        for n in (b, wall):
            n.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)


def test_the_shared_clock_moves_to_the_next_node_when_its_owner_leaves(ros_domain: int) -> None:
    """A container's node that exits first is taken out of the spin: had it kept the only
    /clock subscription, the others' sim time would have stood still from then on."""
    from rclpy.experimental import EventsExecutor

    from pliant_nodes.runtime import InputShares

    context = rclpy.Context()
    rclpy.init(context=context, domain_id=ros_domain)
    try:
        sim = [Parameter("use_sim_time", value=True)]
        a, b, c = (Node(n, context=context, parameter_overrides=sim) for n in ("oa", "ob", "oc"))
        wall = Node("owall", context=context)
        shares = InputShares()
        assert share_clocks([a, b, c, wall], shares) == 2
        assert len(shares.clocks) == 1 and shares.clocks[0].owner is a
        pub = wall.create_publisher(Clock, "/clock", 10)
        executor = EventsExecutor(context=context)
        for n in (a, b, c, wall):
            executor.add_node(n)

        def reach(seconds: float, nodes: tuple[Node, ...]) -> bool:
            want = int(seconds * 1e9)
            deadline = time.monotonic() + 10.0
            while time.monotonic() < deadline:
                if all(n.get_clock().now().nanoseconds == want for n in nodes):
                    return True
                pub.publish(Clock(clock=rclpy.time.Time(nanoseconds=want).to_msg()))
                executor.spin_once(timeout_sec=0.02)
            return False

        assert reach(1.0, (a, b, c))
        shares.leave(a)
        executor.remove_node(a)  # as run_nodes does with a node that asked to exit
        assert shares.clocks[0].owner is b
        deadline = time.monotonic() + 5.0  # the old one goes once the executor lets go of it
        while b.count_subscribers("/clock") != 1 and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.02)
        assert b.count_subscribers("/clock") == 1, "one /clock subscription for the process, not two"
        assert reach(2.0, (b, c)), "the others' sim time stood still after the owner left"
        shares.leave(c)  # a member leaving changes nothing for the owner
        executor.remove_node(c)
        assert reach(3.0, (b,))
        shares.leave(b)
        assert shares.clocks == []
        executor.shutdown()
        for n in (a, b, c, wall):
            n.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)
