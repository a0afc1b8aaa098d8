"""``player`` (package pliant_bag): publishes a bag's recorded bytes unchanged, with the
recorded inter-message timing (× ``rate``), on the recorded topics (``remap`` renames) with
the recorded QoS (transient_local topics reach late joiners).

Options: ``loop``, ``start_offset_s``, ``duration_s``, ``topics`` / ``include`` /
``exclude``, ``clock`` (publish /clock with bag time so that ``use_sim_time`` nodes follow
the bag; refused for a bag whose own /clock is played), ``start_paused``; services
``player/pause``, ``player/resume``, ``player/step``; progress logged every
``progress_period_s``. Plays bags written by the real ``ros2 bag`` (sqlite3 and MCAP, split
bags, older metadata versions, a bare .mcap / .db3 file); topics
whose type is not installed are skipped with a warning naming them.

Playing starts only once subscribers can receive the first message: by default
(``match_existing``) every subscriber the graph already lists on a played topic (or
/clock) must have matched its publisher, with matching steady for ``settle_s``; ``wait_for``
names topics that must have a matched subscriber (a topic nobody lists yet gets
``discovery_s`` from start-up for a subscriber to be discovered), ``wait_for_subscribers`` a count for
every topic, ``delay_s`` a minimum wait; ``wait_timeout_s`` bounds it all (then a warning
names what is missing, and playing starts). Reports completion (run_status) and ends
when the bag is played (unless ``loop``).
"""

from __future__ import annotations

import re
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from rclpy.duration import Duration
from rosbags.interfaces import Connection
from rosgraph_msgs.msg import Clock
from std_srvs.srv import Trigger

from pliant_bag.errors import BagError
from pliant_bag.qos import for_playback
from pliant_bag.reader import Bag, read_messages
from pliant_core.errors import ConfigError
from pliant_core.params import Param
from pliant_nodes import conversions as cv
from pliant_nodes.interfaces import message_class, publisher, service, topic
from pliant_nodes.params import declare_table
from pliant_nodes.runtime import PliantNode, run

PLAYER_PARAMS: dict[str, Param] = {
    "bag": Param("", "bag directory to play (required)"),
    "rate": Param(1.0, "playback speed factor", 0.01, 1000.0),
    "loop": Param(False, "start again at the end"),
    "start_offset_s": Param(0.0, "skip this much of the bag's beginning, s", 0.0, 1e9),
    "duration_s": Param(0.0, "play only this much bag time, s (0 = to the end)", 0.0, 1e9),
    "topics": Param("", "comma-separated topics to play (\"\" = all)"),
    "include": Param("", "regular expression a topic must match (\"\" = any)"),
    "exclude": Param("", "regular expression of topics not to play"),
    "remap": Param("", "comma-separated renames, e.g. /a:=/b,/c:=/d"),
    "clock": Param(False, "publish /clock with the bag's time"),
    "clock_rate_hz": Param(100.0, "/clock rate, Hz", 1.0, 10000.0),
    "start_paused": Param(False, "wait for player/resume (or player/step) before publishing"),
    "delay_s": Param(0.5, "wait at least this long after start-up before playing, s", 0.0, 3600.0),
    "match_existing": Param(True, "before the first message, wait until the subscribers the graph shows on the "
                                  "played topics (or /clock) have matched, steady for settle_s"),
    "settle_s": Param(0.5, "matching must be unchanged this long before playing starts, s", 0.0, 60.0),
    "discovery_s": Param(4.0, "with match_existing, how long after start-up a played topic that no subscriber "
                              "lists yet waits for one to be discovered, s", 0.0, 600.0),
    "wait_for": Param("", "comma-separated topics (as played, after remap) that must each have a matched "
                      "subscriber before playing starts"),
    "wait_for_subscribers": Param(0, "also wait until every played topic has this many matched subscribers",
                                  0, 1000),
    "wait_timeout_s": Param(30.0, "give up waiting for subscribers after this long (warn, then play), s",
                            0.0, 3600.0),
    "progress_period_s": Param(1.0, "progress log period, s (0 = none)", 0.0, 3600.0),
}


class Player(PliantNode):
    def __init__(self, **node_options: Any) -> None:
        super().__init__("player", **node_options)
        p = declare_table(self, PLAYER_PARAMS)
        if not p["bag"]:
            raise ConfigError("player: the bag parameter is required (-p bag:=PATH)")
        try:
            self.include = re.compile(p["include"]) if p["include"] else None
            self.exclude = re.compile(p["exclude"]) if p["exclude"] else None
        except re.error as exc:
            raise ConfigError(f"player: include/exclude is not a valid regular expression: {exc}") from None
        self.remap: dict[str, str] = {}
        for item in filter(None, (r.strip() for r in p.remap.split(","))):
            src, sep, dst = item.partition(":=")
            if not sep or not src or not dst:
                raise ConfigError(f"player: remap entries are FROM:=TO, got {item!r}")
            self.remap[src] = dst
        self.only = {t.strip() for t in p.topics.split(",") if t.strip()}
        self.p = p
        self.path = Path(p["bag"])
        self.bag = Bag(self.path)  # BagError (a ConfigError-like ValueError) → exit 2
        self.reader = self.bag.reader
        self.pubs: dict[int, Any] = {}
        self.pub_names: dict[str, Any] = {}
        skipped: list[str] = []
        for c in self.reader.connections:
            if not self.selected(c.topic):
                continue
            try:
                cls = message_class(c.msgtype)
            except (ImportError, AttributeError, ValueError):
                skipped.append(f"{c.topic} [{c.msgtype}]")
                continue
            qos = for_playback(c.ext.offered_qos_profiles)  # type: ignore[union-attr]
            name = self.remap.get(c.topic, c.topic)
            if name not in self.pub_names:
                self.pub_names[name] = self.create_publisher(cls, name, qos)
            self.pubs[c.id] = self.pub_names[name]
        if skipped:
            self.get_logger().warning(f"skipping topics whose type is not installed here: {', '.join(skipped)}")
        if not self.pubs:
            raise BagError(f"{self.path}: no topic to play (selection or types)")
        self.conns = [c for c in self.reader.connections if c.id in self.pubs]
        # The messages' own times, not metadata.yaml's (some real bags disagree with their files).
        first = next(read_messages(self.reader, self.conns), None)
        last_ts = max((ts for _, ts, _ in read_messages(self.reader, self.conns)), default=0) if first else 0
        if first is None:
            raise BagError(f"{self.path}: the selected topics hold no message")
        self.t0 = first[1] + int(p.start_offset_s * 1e9)
        end = last_ts
        if p.duration_s > 0:
            end = min(end, self.t0 + int(p.duration_s * 1e9))
        self.t_end = end
        self.rate = p.rate
        self.stream: Iterator[tuple[Connection, int, bytes]] = self.open_stream()
        self.pending: tuple[Connection, int, bytes] | None = None
        self.paused = p.start_paused
        self.wall0: int | None = None   # node time (ns) at which bag time t0 plays
        self.pause_at: int | None = None
        self.created = self.now_ns()
        self.start_after = self.created + int(p.delay_s * 1e9)
        self.played = 0
        self.loops = 0
        self.bag_now = self.t0
        self.done = False
        clock_name = topic("clock").name
        if p.clock and clock_name in self.pub_names:
            # Two publishers on /clock, each jumping the other's time back and forth.
            raise ConfigError(f"player: the bag recorded {clock_name}, which is played with the rest: clock:=true "
                              f"(--clock) would publish a second one; leave it out, or exclude {clock_name} "
                              f"(--exclude '^{clock_name}$') to play the player's own")
        self.pub_clock = publisher(self, "clock") if p.clock else None
        if self.pub_clock is not None:
            self.pub_names[self.pub_clock.topic_name] = self.pub_clock
        self.wait_for = [t.strip() for t in p.wait_for.split(",") if t.strip()]
        unknown = [t for t in self.wait_for if t not in self.pub_names]
        if unknown:
            raise ConfigError(f"player: wait_for names topic(s) {unknown} that are not played; played: "
                              f"{sorted(self.pub_names)}")
        self.match_seen: tuple[tuple[int, int], ...] | None = None
        self.match_since = 0
        self.srv = [service(self, "player_pause", self.on_pause), service(self, "player_resume", self.on_resume),
                    service(self, "player_step", self.on_step)]
        self.lock = threading.RLock()
        self.wake = threading.Event()
        self.stopping = False
        self.thread = threading.Thread(target=self.play_loop, name="player", daemon=True)
        self.clock_timer = self.create_timer(1.0 / p.clock_rate_hz, self.tick_clock) \
            if self.pub_clock is not None else None
        period = p.progress_period_s
        self.progress_timer = self.create_timer(period, self.progress) if period > 0 else None
        self.thread.start()
        self.get_logger().info(f"playing {self.path}: {len(self.pubs)} topics, {(end - self.t0) * 1e-9:.3f} s "
                               f"at {self.rate:g}x{' (loop)' if p['loop'] else ''}{' (paused)' if self.paused else ''}")

    def selected(self, topic: str) -> bool:
        if self.only and topic not in self.only:
            return False
        if self.include is not None and not self.include.search(topic):
            return False
        return not (self.exclude is not None and self.exclude.search(topic))

    def open_stream(self) -> Iterator[tuple[Connection, int, bytes]]:
        return read_messages(self.reader, self.conns, start=self.t0, stop=self.t_end + 1)

    def now_ns(self) -> int:
        return time.monotonic_ns()

    def next_message(self) -> tuple[Connection, int, bytes] | None:
        if self.pending is None:
            self.pending = next(self.stream, None)
        return self.pending

    def publish_one(self, m: tuple[Connection, int, bytes]) -> None:
        conn, ts, data = m
        self.pubs[conn.id].publish(data)
        self.played += 1
        self.bag_now = ts
        self.pending = None

    def play_loop(self) -> None:
        """The playback thread: sleeps until each message is due (a timer would publish in
        bursts of its own period), publishes it, and waits on pause / before the start."""
        while not self.stopping:
            with self.lock:
                delay = self.advance()
            if delay is None:
                return
            if delay > 0:
                self.wake.wait(min(delay, 0.05))
                self.wake.clear()

    def advance(self) -> float | None:
        """Publish what is due; the seconds until the next message (None: playing is over)."""
        if self.done:
            return None
        if self.paused:
            return 0.05
        now = self.now_ns()
        if now < self.start_after:
            return (self.start_after - now) * 1e-9
        if self.wall0 is None:
            waiting = self.still_waiting(now)
            if waiting:
                if (now - self.start_after) * 1e-9 < self.p.wait_timeout_s:
                    return 0.02
                self.get_logger().warning(f"playing without: {'; '.join(waiting)} (wait_timeout_s "
                                          f"{self.p.wait_timeout_s:g} s passed)")
            matched = {n: p.get_subscription_count() for n, p in sorted(self.pub_names.items())}
            self.get_logger().info(f"starting after {(now - self.created) * 1e-9:.2f} s; matched subscribers: "
                                   + ", ".join(f"{n} {c}" for n, c in matched.items()))
            self.wall0 = now
        bag_due = self.t0 + int((now - self.wall0) * self.rate)
        while (m := self.next_message()) is not None and m[1] <= bag_due:
            self.publish_one(m)
        m = self.next_message()
        if m is None:
            if self.p.loop:
                self.loops += 1
                self.stream = self.open_stream()
                self.wall0 = now
                return 0.0
            self.finish()
            return None
        return (m[1] - bag_due) / self.rate * 1e-9

    def still_waiting(self, now: int) -> list[str]:
        """What playing still waits for (empty: start). Matching is publisher-side: a
        subscriber counts once its reader has matched this node's writer, not when the graph
        merely lists it."""
        state = tuple((pub.get_subscription_count(), self.count_subscribers(name))
                      for name, pub in sorted(self.pub_names.items()))
        if state != self.match_seen:
            self.match_seen, self.match_since = state, now
        out = []
        for name in self.wait_for:
            if self.pub_names[name].get_subscription_count() < 1:
                out.append(f"a subscriber on {name}")
        need = self.p.wait_for_subscribers
        for name, pub in sorted(self.pub_names.items()):
            if need and pub.get_subscription_count() < need:
                out.append(f"{need} subscribers on {name}")
        if self.p.match_existing:
            young = (now - self.created) * 1e-9 < self.p.discovery_s
            for (matched, listed), name in zip(state, sorted(self.pub_names), strict=True):
                if matched < listed:
                    out.append(f"{listed - matched} listed subscriber(s) of {name} to match")
                elif listed == 0 and young:
                    out.append(f"discovery of subscribers on {name}")
            if not out and (now - self.match_since) * 1e-9 < self.p.settle_s:
                out.append("matching to settle")
        return out

    def tick_clock(self) -> None:
        with self.lock:
            self._tick_clock()

    def _tick_clock(self) -> None:
        if self.pub_clock is None or self.done:
            return
        if self.wall0 is None or self.paused:
            t = self.bag_now
        else:
            t = min(self.t0 + int((self.now_ns() - self.wall0) * self.rate), self.t_end)
        self.pub_clock.publish(Clock(clock=cv.stamp_from_seconds(t * 1e-9)))

    def progress(self) -> None:
        span = max(self.t_end - self.t0, 1)
        frac = min(max((self.bag_now - self.t0) / span, 0.0), 1.0)
        self.get_logger().info(f"{(self.bag_now - self.t0) * 1e-9:8.3f} / {span * 1e-9:.3f} s ({frac * 100:5.1f} %), "
                               f"{self.played} messages{' [paused]' if self.paused else ''}")

    def finish(self) -> None:
        self.done = True
        # Delivery is asynchronous: let reliable subscribers acknowledge everything before the
        # publishers go away with the node.
        for pub in self.pub_names.values():
            try:
                pub.wait_for_all_acked(Duration(seconds=5))
            except Exception:  # best-effort publishers or an rmw without the call
                pass
        self.get_logger().info(f"played {self.played} messages from {self.path}")
        self.publish_metrics({"player_messages": self.played})
        self.report_status(True, f"played {self.played} messages")
        self.request_exit(0)

    # ---------------------------------------------------------------- services
    def on_pause(self, req: Trigger.Request, res: Trigger.Response) -> Trigger.Response:
        with self.lock:
            out = self._on_pause(res)
        self.wake.set()
        return out

    def _on_pause(self, res: Trigger.Response) -> Trigger.Response:
        if not self.paused:
            self.paused = True
            self.pause_at = self.now_ns()
        res.success, res.message = True, f"paused at bag time {(self.bag_now - self.t0) * 1e-9:.3f} s"
        return res

    def on_resume(self, req: Trigger.Request, res: Trigger.Response) -> Trigger.Response:
        with self.lock:
            out = self._on_resume(res)
        self.wake.set()
        return out

    def _on_resume(self, res: Trigger.Response) -> Trigger.Response:
        if self.paused:
            self.paused = False
            now = self.now_ns()
            # Continue from the next message's bag time as if no time had passed.
            m = self.next_message()
            anchor = m[1] if m is not None else self.bag_now
            self.wall0 = now - int((anchor - self.t0) / self.rate)
            self.start_after = min(self.start_after, now)
        res.success, res.message = True, "playing"
        return res

    def on_step(self, req: Trigger.Request, res: Trigger.Response) -> Trigger.Response:
        with self.lock:
            out = self._on_step(res)
        self.wake.set()
        return out

    def _on_step(self, res: Trigger.Response) -> Trigger.Response:
        if not self.paused:
            res.success, res.message = False, "step works while paused (call player/pause first)"
            return res
        m = self.next_message()
        if m is None:
            res.success, res.message = False, "end of the bag"
            return res
        self.publish_one(m)
        res.success, res.message = True, f"published {m[0].topic} at bag time {(m[1] - self.t0) * 1e-9:.6f} s"
        return res

    def destroy_node(self) -> None:
        self.stopping = True
        self.wake.set()
        if self.thread.is_alive():
            self.thread.join(timeout=2.0)
        self.bag.close()
        super().destroy_node()


def main(args: list[str] | None = None) -> int:
    return run(Player, args)


if __name__ == "__main__":
    sys.exit(main())
