"""Composed nodes reading one topic raw share one subscription: each still gets every sample,
one reader's error does not starve the others, and a leaving owner hands the subscription on."""

from __future__ import annotations

import time
from collections.abc import Callable

import pytest

rclpy = pytest.importorskip("rclpy")

from rclpy.experimental import EventsExecutor  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.qos import QoSProfile, ReliabilityPolicy  # noqa: E402
from rclpy.serialization import deserialize_message  # noqa: E402
from std_msgs.msg import Int32  # noqa: E402

from pliant_nodes.runtime import InputShares  # noqa: E402

TOPIC = "/shared_inputs/state"


def test_raw_readers_of_one_topic_share_a_subscription_and_the_next_takes_it_over(ros_domain: int) -> None:
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=ros_domain)
    try:
        a, b, c, other = (Node(n, context=context) for n in ("sa", "sb", "sc", "sother"))
        got: dict[str, list[int]] = {"a": [], "b": [], "c": [], "py": [], "best_effort": []}

        def reader(key: str) -> Callable[[bytes], None]:
            def on(raw: bytes) -> None:
                got[key].append(deserialize_message(raw, Int32).data)
            return on

        def fails(raw: bytes) -> None:
            got["a"].append(deserialize_message(raw, Int32).data)
            raise RuntimeError("a reader's bug")

        a.create_subscription(Int32, TOPIC, fails, 10, raw=True)
        b.create_subscription(Int32, TOPIC, reader("b"), 10, raw=True)
        c.create_subscription(Int32, TOPIC, reader("c"), 10, raw=True)
        # Not shared: a Python message (the node's own object), and another QoS.
        c.create_subscription(Int32, TOPIC, lambda m: got["py"].append(m.data), 10)
        c.create_subscription(Int32, TOPIC, reader("best_effort"), QoSProfile(
            depth=10, reliability=ReliabilityPolicy.BEST_EFFORT), raw=True)
        shares = InputShares()
        assert shares.share([a, b, c, other]) == 2, "b's and c's raw reliable readers fold into a's"
        assert len(shares.groups) == 1 and shares.groups[0].owner is a
        assert len(list(b.subscriptions)) == 0 and len(list(c.subscriptions)) == 2

        pub = other.create_publisher(Int32, TOPIC, 10)
        executor = EventsExecutor(context=context)
        for n in (a, b, c, other):
            executor.add_node(n)

        def publish_until(value: int, done: Callable[[], bool]) -> None:
            deadline = time.monotonic() + 15.0
            while time.monotonic() < deadline and not done():
                pub.publish(Int32(data=value))
                try:
                    executor.spin_once(timeout_sec=0.05)
                except RuntimeError as exc:
                    assert "a reader's bug" in str(exc)

        publish_until(1, lambda: bool(got["b"] and got["c"] and got["py"] and got["best_effort"]))
        assert pub.get_subscription_count() == 3, "one shared raw reader for three nodes, and c's other two"
        assert got["a"] and got["b"] and got["c"], "every reader had the sample, a's error notwithstanding"
        assert set(got["a"]) == set(got["b"]) == set(got["c"]) == {1}

        shares.leave(a)  # a asked to exit: b opens the subscription for itself and c
        executor.remove_node(a)
        assert shares.groups[0].owner is b and len(list(a.subscriptions)) == 0 and len(list(b.subscriptions)) == 1
        n_a = len(got["a"])
        publish_until(2, lambda: 2 in got["b"] and 2 in got["c"])
        assert 2 in got["b"] and 2 in got["c"], "the readers left went on getting samples"
        assert len(got["a"]) == n_a, "a left: its callback is not called any more"
        shares.leave(b)
        shares.leave(c)
        assert shares.groups == []
        executor.shutdown()
        for n in (a, b, c, other):
            n.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)
