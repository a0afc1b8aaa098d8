"""A minimal Foxglove WebSocket protocol client for the tests (``foxglove.sdk.v1``): it keeps
the advertised channels, subscribes by topic, and collects the messages, time and status.

Like Foxglove itself, it subscribes again to a topic it wants when that topic is advertised
anew (a new channel id): the bridge re-advertises a channel whose subscription raced its
advertisement (foxglove-sdk can advertise a channel before it accepts subscriptions to it),
and a client that did not follow would never get that topic."""

from __future__ import annotations

import json
import struct
import threading
import time
from typing import Any

from websockets.exceptions import ConnectionClosed
from websockets.sync.client import ClientConnection, connect

SUBPROTOCOL = "foxglove.sdk.v1"


def open_socket(url: str, timeout_s: float = 30.0) -> ClientConnection:
    """Connect, retrying until the server listens (it starts with the run)."""
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            return connect(url, subprotocols=[SUBPROTOCOL], open_timeout=5, legacy=True)  # type: ignore[list-item]
        except OSError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.2)


class FoxClient:
    def __init__(self, url: str) -> None:
        self.ws = open_socket(url)
        self.lock = threading.Condition()
        self.server_info: dict[str, Any] = {}
        self.channels: dict[int, dict[str, Any]] = {}  # advertised now
        self.ever: dict[str, dict[str, Any]] = {}  # topic → its last advertisement
        self.unadvertised: list[str] = []
        self.status: list[dict[str, Any]] = []
        self.times: list[int] = []
        self.messages: dict[str, list[tuple[int, bytes]]] = {}  # topic → (log time ns, CDR bytes)
        self.subscriptions: dict[int, str] = {}
        self.subscribed: dict[str, int] = {}  # topic wanted → the channel id subscribed to
        self.resubscribed: list[str] = []  # topics subscribed again after a new advertisement
        self.send_lock = threading.Lock()
        self.next_id = 1
        self.closed = False
        self.thread = threading.Thread(target=self._read, daemon=True)
        self.thread.start()

    def _read(self) -> None:
        try:
            for frame in self.ws:
                with self.lock:
                    if isinstance(frame, str):
                        self._control(json.loads(frame))
                    elif frame[0] == 1:
                        sub_id, log_time = struct.unpack_from("<IQ", frame, 1)
                        topic = self.subscriptions.get(sub_id)
                        if topic is not None:
                            self.messages.setdefault(topic, []).append((log_time, bytes(frame[13:])))
                    elif frame[0] == 2:
                        self.times.append(struct.unpack_from("<Q", frame, 1)[0])
                    self.lock.notify_all()
        except ConnectionClosed:
            pass
        finally:
            with self.lock:
                self.closed = True
                self.lock.notify_all()

    def _control(self, msg: dict[str, Any]) -> None:
        op = msg.get("op")
        if op == "serverInfo":
            self.server_info = msg
        elif op == "advertise":
            again = []
            for c in msg["channels"]:
                self.channels[c["id"]] = c
                self.ever[c["topic"]] = c
                if self.subscribed.get(c["topic"], c["id"]) != c["id"]:
                    again.append(c["topic"])
            if again:
                self.resubscribed.extend(again)
                self._send_subscribe(again)
        elif op == "unadvertise":
            for cid in msg["channelIds"]:
                c = self.channels.pop(cid, None)
                if c is not None:
                    self.unadvertised.append(c["topic"])
        elif op == "status":
            self.status.append(msg)

    def wait(self, predicate: Any, timeout_s: float) -> bool:
        deadline = time.monotonic() + timeout_s
        with self.lock:
            while not predicate():
                left = deadline - time.monotonic()
                if left <= 0 or self.closed:
                    return bool(predicate())
                self.lock.wait(left)
            return True

    def topics(self) -> dict[str, dict[str, Any]]:
        with self.lock:
            return {c["topic"]: c for c in self.channels.values()}

    def subscribe(self, *topics: str) -> None:
        with self.lock:
            self._send_subscribe(list(topics))

    def _send_subscribe(self, topics: list[str]) -> None:
        """Subscribe to each topic's current channel (the caller holds ``lock``)."""
        by_topic = {c["topic"]: cid for cid, c in self.channels.items()}
        subs = []
        for t in topics:
            self.subscriptions[self.next_id] = t
            self.subscribed[t] = by_topic[t]
            subs.append({"id": self.next_id, "channelId": by_topic[t]})
            self.next_id += 1
        self.send(json.dumps({"op": "subscribe", "subscriptions": subs}))

    def send(self, data: str | bytes) -> None:
        with self.send_lock:  # the reader thread sends too (subscribing again)
            self.ws.send(data)

    def count(self, topic: str) -> int:
        with self.lock:
            return len(self.messages.get(topic, []))

    def close(self) -> None:
        self.ws.close()
        self.thread.join(timeout=5.0)
