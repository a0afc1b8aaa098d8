"""The Foxglove bridge in this process: a client's subscription that raced a channel's
advertisement gets the channel advertised again (foxglove-sdk can advertise a channel before
it accepts subscriptions to it), at most READVERTISE_MAX times; a client's subscription to a
channel that never existed changes nothing."""

from __future__ import annotations

import logging
from collections.abc import Iterator

import pytest
from fox_client import FoxClient

pytestmark = pytest.mark.graph


@pytest.fixture
def bridge(ros_domain: int) -> Iterator[object]:
    import rclpy
    from rclpy.context import Context
    from rclpy.parameter import Parameter

    from pliant_viz.bridge import FoxgloveBridge

    ctx = Context()
    rclpy.init(context=ctx, domain_id=ros_domain, args=[])
    node = FoxgloveBridge(context=ctx, parameter_overrides=[Parameter("port", value=0)])
    try:
        yield node
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)


def raced(channel_id: int) -> None:
    """What the server logs when a client subscribes to a channel it does not know."""
    logging.getLogger("foxglove.websocket.connected_client").error(
        f"Client 127.0.0.1:1 attempted to subscribe to unknown channel: {channel_id}")


def test_a_raced_subscription_gets_the_channel_advertised_again(bridge: object) -> None:
    from pliant_viz.bridge import READVERTISE_MAX, FoxgloveBridge

    assert isinstance(bridge, FoxgloveBridge)
    bridge.advertise("/x", "std_msgs/msg/String")
    client = FoxClient(bridge.url)
    try:
        assert client.wait(lambda: "/x" in client.topics(), 10)
        first = client.topics()["/x"]["id"]
        raced(987654)  # never ours: nothing happens
        raced(first)
        bridge.follow_clients()
        assert client.wait(lambda: "/x" in client.topics() and client.topics()["/x"]["id"] != first, 10)
        assert client.unadvertised == ["/x"]
        for _ in range(READVERTISE_MAX + 2):
            raced(bridge.channels["/x"].id())
            bridge.follow_clients()
        assert bridge.readvertised["/x"] == READVERTISE_MAX  # then it gives up
        assert "/x" in bridge.channels
    finally:
        client.close()
