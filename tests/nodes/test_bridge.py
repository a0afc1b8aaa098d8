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


def _unread_client_after(burst: int, backlog: int, what: str) -> str:
    """A client that reads nothing while the server queues ``burst`` time messages (``time``)
    or data messages (``data``) for it: "connected" or "disconnected" once it reads again."""
    import json
    import socket
    import time

    import foxglove
    from foxglove.websocket import Capability
    from websockets.exceptions import ConnectionClosed
    from websockets.sync.client import connect

    ctx = foxglove.Context()
    server = foxglove.start_server(name="t", host="127.0.0.1", port=0, capabilities=[Capability.Time],
                                   supported_encodings=["cdr"], context=ctx, message_backlog_size=backlog)
    channel = foxglove.Channel("/t", schema=foxglove.Schema(name="std_msgs/msg/String", encoding="ros2msg",
                                                            data=b"string data\n"), message_encoding="cdr", context=ctx)
    ws = connect(f"ws://127.0.0.1:{server.port}", subprotocols=["foxglove.sdk.v1"], open_timeout=5, legacy=True)
    try:
        ws.socket.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
        advert = next(m for m in (json.loads(ws.recv(timeout=5)) for _ in range(3)) if m["op"] == "advertise")
        ws.send(json.dumps({"op": "subscribe", "subscriptions": [{"id": 1, "channelId": advert["channels"][0]["id"]}]}))
        time.sleep(0.5)
        for k in range(burst):
            if what == "time":
                server.broadcast_time(k + 1)
            else:
                channel.log(b"\x00\x01\x00\x00" + b"x" * 100)
        time.sleep(1.0)
        try:
            while True:
                ws.recv(timeout=1.0)
        except TimeoutError:
            return "connected"
        except ConnectionClosed:
            return "disconnected"
    finally:
        ws.close()
        server.stop()


def test_the_server_drops_a_client_whose_time_queue_overflows_but_only_old_data_otherwise() -> None:
    """What check_time_queue rests on (foxglove-sdk 0.30): data beyond the backlog drops the
    oldest messages, time messages beyond it disconnect the client."""
    assert _unread_client_after(20_000, 16, "data") == "connected"
    # 100,000 time messages (1.3 MB) are more than the socket buffers of a client that reads
    # nothing take, so the server's writer blocks and the queue must overflow. With 100 (1.3 kB)
    # the overflow depended on the burst outrunning the writer: a loaded suite saw them drained.
    assert _unread_client_after(100_000, 16, "time") == "disconnected"
    assert _unread_client_after(100, 1024, "time") == "connected"


def test_a_backlog_too_small_for_the_time_messages_is_refused_naming_both() -> None:
    from pliant_core.errors import ConfigError
    from pliant_orchestrator.paramcheck import check_parameters
    from pliant_orchestrator.scenario import ScenarioError
    from pliant_viz.params import check_time_queue

    check_time_queue({"sim_time": True, "backlog": 200, "time_rate_hz": 20.0})
    check_time_queue({"sim_time": False, "backlog": 16})  # no time messages: any backlog
    with pytest.raises(ConfigError, match=r"backlog 16 holds 0.8 s .* time_rate_hz 20.*backlog >= 200"):
        check_time_queue({"sim_time": True, "backlog": 16})
    with pytest.raises(ScenarioError, match=r"foxglove_bridge: backlog 16"):  # before anything starts
        check_parameters("foxglove_bridge", "foxglove_bridge", {"sim_time": True, "backlog": 16})
