"""``foxglove_bridge`` (package pliant_viz): the live graph over the Foxglove WebSocket protocol.

Every topic in the graph that has a publisher (or only ``topics``, filtered by ``include`` /
``exclude``) is advertised to Foxglove clients as a channel with its ROS 2 schema (encoding
``ros2msg``: the type's full definition with its dependencies, as rosbag2 stores it) and
message encoding ``cdr``. A topic is subscribed in ROS only while some client subscribes to
its channel, and its serialized bytes are relayed unchanged: nothing is deserialised on the
way. The graph is scanned every ``scan_period_s``: a topic that appears is advertised, one
whose last publisher has gone is unadvertised (after two scans without one).

Time: with ``sim_time`` the server advertises the ``time`` capability and sends the graph's
clock (``/clock``, read from its bytes: the node itself keeps wall time, which spares it
rclpy's time source) at ``time_rate_hz``; every relayed message is stamped with that clock,
so plots follow sim time. Without it, messages are stamped with the wall clock.

A slow client never stalls the graph: the server (foxglove-sdk) keeps at most ``backlog``
messages per client and drops the oldest; the bridge counts the times a client's queue was
full (metric ``foxglove_outbox_full``). The server queues time messages in a queue of the
same size but disconnects a client whose time queue is full, so with ``sim_time`` the
backlog must hold 10 s of them (:func:`pliant_viz.params.check_time_queue`). Garbage from a
client gets a protocol status error; the run goes on.
"""

from __future__ import annotations

import json
import logging
import os
import re
import struct
import sys
import threading
from collections import deque
from pathlib import Path
from typing import Any

import foxglove
from foxglove.websocket import Capability, ChannelView, Client, ServerListener
from rclpy.qos import QoSProfile
from rclpy.subscription import Subscription

from pliant_bag.qos import for_subscription
from pliant_bag.types import typestore
from pliant_core.errors import ConfigError
from pliant_nodes.interfaces import message_class, subscription
from pliant_nodes.params import declare_table
from pliant_nodes.runtime import PliantNode, run, take_queued
from pliant_viz.params import BRIDGE_PARAMS, check_time_queue

SKIP = ("/rosout", "/parameter_events")
_UNKNOWN_CHANNEL = re.compile(r"subscribe to unknown channel: (\d+)")
READVERTISE_MAX = 5  # per topic  # every node has them; nothing to look at
UNADVERTISE_AFTER_SCANS = 2


class _Listener(ServerListener):
    """Counts each channel's subscribed clients (the server calls it from its own thread)."""

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.subscribed: dict[int, set[int]] = {}

    def on_subscribe(self, client: Client, channel: ChannelView) -> None:
        with self.lock:
            self.subscribed.setdefault(channel.id, set()).add(client.id)

    def on_unsubscribe(self, client: Client, channel: ChannelView) -> None:
        with self.lock:
            self.subscribed.get(channel.id, set()).discard(client.id)

    def clients(self) -> int:
        with self.lock:
            return len(set().union(*self.subscribed.values())) if self.subscribed else 0


class _ServerLogWatch(logging.Handler):
    """The server reports through Python logging. A client whose queue is full (the server
    then drops its oldest messages): counted. A client that subscribed to a channel the
    server did not know yet (foxglove-sdk 0.30 can send a new channel's advertisement before
    it accepts subscriptions to it: 1 of 15 trials of 15 channels created at once, with two
    busy loops): the channel is advertised again, so that the client subscribes again.
    Other warnings and errors go on to the node's log."""

    def __init__(self, node: FoxgloveBridge) -> None:
        super().__init__(logging.INFO)
        self.node = node
        self.full = 0

    def emit(self, record: logging.LogRecord) -> None:
        text = record.getMessage()
        raced = _UNKNOWN_CHANNEL.search(text)
        if raced:
            self.node.raced.append(int(raced.group(1)))  # (deque: safe from the server's thread)
        elif "full" in text and "outbox" in text:
            self.full += 1
            self.node.get_logger().warning(f"foxglove: {text}: its oldest messages are dropped",
                                           throttle_duration_sec=5.0)
        elif record.levelno >= logging.WARNING:
            self.node.get_logger().warning(f"foxglove: {text}", throttle_duration_sec=2.0)


class FoxgloveBridge(PliantNode):
    executor_kind = "events"  # every message is a callback: see the measurement in pliant_viz's README

    def __init__(self, **node_options: Any) -> None:
        super().__init__("foxglove_bridge", **node_options)
        p = declare_table(self, BRIDGE_PARAMS)
        check_time_queue(p)
        try:
            self.include = re.compile(p["include"]) if p["include"] else None
            self.exclude = re.compile(p["exclude"]) if p["exclude"] else None
        except re.error as exc:
            raise ConfigError(f"foxglove_bridge: include / exclude must be valid regular expressions ({exc})") from None
        self.explicit = {t.strip() for t in p.topics.split(",") if t.strip()}
        self.depth = p.depth
        self.take_batch = p.take_batch
        self.sim_time = p.sim_time
        self.sim_ns = 0  # the newest /clock time (with sim_time)
        self.listener = _Listener()
        self.server_log = _ServerLogWatch(self)
        sdk_log = logging.getLogger("foxglove")
        sdk_log.setLevel(logging.INFO)
        sdk_log.addHandler(self.server_log)
        sdk_log.propagate = False
        self.fx_context = foxglove.Context()
        try:
            self.server = foxglove.start_server(
                name=f"pliant {os.environ.get('PLIANT_RUN_ID', '')}".strip(), host=p.host, port=p.port,
                capabilities=[Capability.Time] if self.sim_time else [], server_listener=self.listener,
                supported_encodings=["cdr"], context=self.fx_context, message_backlog_size=p.backlog)
        except Exception as exc:  # the SDK raises its own error type for a port in use or a bad address
            raise ConfigError(f"foxglove_bridge: cannot listen on {p['host']}:{p['port']} ({exc})") from None
        self.url = f"ws://{p['host']}:{self.server.port}"
        self.channels: dict[str, foxglove.Channel] = {}
        self.types: dict[str, str] = {}
        self.subs: dict[str, Subscription] = {}
        self.absent: dict[str, int] = {}  # advertised topic → scans without a publisher
        self.raced: deque[int] = deque()  # channel ids a client could not subscribe to yet
        self.readvertised: dict[str, int] = {}
        self.skipped: set[str] = set()
        self.relayed = 0
        self.closed = False
        self._write_address()
        self.get_logger().info(f"Foxglove: open {self.url} (Open connection → Foxglove WebSocket)")
        self.scan_timer = self.create_timer(p.scan_period_s, self.scan)
        self.sub_timer = self.create_timer(0.1, self.follow_clients, clock=self.steady)
        self.report_timer = self.create_timer(5.0, self.report, clock=self.steady)
        rate = p.time_rate_hz
        self.time_timer = (self.create_timer(1.0 / rate, self.send_time, clock=self.steady)
                           if self.sim_time and rate > 0 else None)
        self.clock_sub = (subscription(self, "clock", self.on_clock, raw=True, latest_only=True)
                          if self.sim_time else None)
        self.last_time = -1
        self.scan()

    def _write_address(self) -> None:
        run_dir = os.environ.get("PLIANT_RUN_DIR")
        if run_dir:
            out = Path(run_dir) / "foxglove.json"
            out.write_text(json.dumps({"url": self.url, "port": self.server.port}) + "\n", encoding="utf-8")

    def wanted(self, name: str) -> bool:
        if self.explicit:
            ok = name in self.explicit
        else:
            ok = not name.endswith(SKIP)
        if ok and self.include is not None and not self.include.search(name):
            ok = False
        return ok and not (self.exclude is not None and self.exclude.search(name))

    def scan(self) -> None:
        """Advertise topics that have a publisher; unadvertise those whose publishers are gone."""
        if self.closed:
            return
        present = set()
        for name, types in self.get_topic_names_and_types():
            if not self.wanted(name) or not self.count_publishers(name):
                continue
            present.add(name)
            if name not in self.channels and name not in self.skipped:
                self.advertise(name, types[0])
        for name in list(self.channels):
            if name in present:
                self.absent.pop(name, None)
                continue
            self.absent[name] = self.absent.get(name, 0) + 1
            if self.absent[name] >= UNADVERTISE_AFTER_SCANS:
                self.unadvertise(name)

    def advertise(self, name: str, msgtype: str) -> None:
        store = typestore()
        if msgtype not in store.fielddefs:
            self.skipped.add(name)
            self.get_logger().warning(f"not offering {name}: type {msgtype} is unknown here")
            return
        definition, _ = store.generate_msgdef(msgtype, ros_version=2)
        schema = foxglove.Schema(name=msgtype, encoding="ros2msg", data=definition.encode("utf-8"))
        self.channels[name] = foxglove.Channel(name, schema=schema, message_encoding="cdr", context=self.fx_context)
        self.types[name] = msgtype
        self.get_logger().info(f"offering {name} [{msgtype}]")

    def unadvertise(self, name: str) -> None:
        self.absent.pop(name, None)
        self._unsubscribe(name)
        channel = self.channels.pop(name, None)
        if channel is not None:
            channel.close()
            self.get_logger().info(f"{name} has no publisher any more: no longer offered")

    def follow_clients(self) -> None:
        """Subscribe in ROS to the topics some client subscribes to, and only those; advertise
        again a channel whose subscription raced its advertisement."""
        if self.closed:
            return
        while self.raced:
            self.readvertise(self.raced.popleft())
        for name, channel in list(self.channels.items()):
            watched = channel.has_sinks()
            if watched and name not in self.subs:
                self._subscribe(name)
            elif not watched and name in self.subs:
                self._unsubscribe(name)

    def readvertise(self, channel_id: int) -> None:
        name = next((n for n, c in self.channels.items() if c.id() == channel_id), None)
        if name is None or self.readvertised.get(name, 0) >= READVERTISE_MAX:
            return  # not one of ours (a client's mistake), or given up on
        self.readvertised[name] = self.readvertised.get(name, 0) + 1
        self._unsubscribe(name)
        self.channels.pop(name).close()
        self.advertise(name, self.types[name])
        self.get_logger().info(f"{name} advertised again: a client subscribed before the server accepted it")

    def _subscribe(self, name: str) -> None:
        offered = [i.qos_profile for i in self.get_publishers_info_by_topic(name)]
        qos: QoSProfile = for_subscription(offered, self.depth)
        log = self.channels[name].base.log  # the SDK's own call: the Python wrapper only re-checks the type
        now = self.stamp_ns

        def relay(data: bytes) -> None:
            log(data, now(), None)
            self.relayed += 1
            if self.take_batch:
                for more, _info in take_queued(sub, self.take_batch):
                    log(more, now(), None)
                    self.relayed += 1

        sub = self.create_subscription(message_class(self.types[name]), name, relay, qos, raw=True)
        self.subs[name] = sub

    def _unsubscribe(self, name: str) -> None:
        sub = self.subs.pop(name, None)
        if sub is not None:
            self.destroy_subscription(sub)

    def on_clock(self, data: bytes) -> None:
        """rosgraph_msgs/Clock from its CDR: encapsulation (4 bytes), int32 sec, uint32 nanosec."""
        if len(data) >= 12:
            sec, nanosec = struct.unpack_from("<iI" if data[1] == 1 else ">iI", data, 4)
            if sec >= 0 and nanosec < 1_000_000_000:
                self.sim_ns = sec * 1_000_000_000 + nanosec

    def stamp_ns(self) -> int:
        """What a relayed message is stamped with: sim time (sim_time) or the wall clock."""
        return self.sim_ns if self.sim_time else self.get_clock().now().nanoseconds

    def send_time(self) -> None:
        now = self.sim_ns
        if now != self.last_time and now > 0:
            self.server.broadcast_time(now)
            self.last_time = now

    def report(self) -> None:
        clients = self.listener.clients()
        self.publish_metrics({"foxglove_clients": clients, "foxglove_channels": len(self.channels),
                              "foxglove_relayed": self.relayed, "foxglove_outbox_full": self.server_log.full})

    def destroy_node(self) -> None:
        if not self.closed:
            self.closed = True
            self.server.stop()
            for channel in self.channels.values():
                channel.close()
            logging.getLogger("foxglove").removeHandler(self.server_log)
            print(f"[foxglove_bridge] relayed {self.relayed} messages on {len(self.channels)} channels; "
                  f"a client's queue was full {self.server_log.full} times", flush=True)
        super().destroy_node()


def main(args: list[str] | None = None) -> int:
    return run(FoxgloveBridge, args)


if __name__ == "__main__":
    sys.exit(main())
