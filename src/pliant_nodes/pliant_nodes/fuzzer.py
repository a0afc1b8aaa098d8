"""``pliant_fuzzer``: plays bad variants of genuine messages into a running graph.

For each topic it is given (``topics``: resolved name = contract id, filled in by ``pliant
fuzz``) it keeps the newest genuine sample; once every topic has one (or ``wait_s`` ran out)
and ``start_after_s`` more passed, it fuzzes the topics one after another (skipping one no
node subscribes to in the running graph): a publisher with
the contract's QoS, a wait for a subscriber to match (``match_s``), every bad variant of the
newest sample (:mod:`pliant_core.fuzz`) ``gap_s`` apart, restamped as if fresh unless the
time is what is wrong, then the publisher is destroyed again (an actuator that holds still
while a stranger publishes on its command topic moves on once it is gone).

What was sent goes to ``<run dir>/fuzz_sent.json`` (topic, variant, wall time) and as run
metrics ``fuzz_variants_sent``, ``fuzz_variants_unsendable`` (a variant the type cannot
hold), ``fuzz_topics_unmatched`` (no subscriber matched in time) and ``fuzz_topics_skipped``. Wall-clock timers: it
runs the same with and without sim time.
"""

from __future__ import annotations

import functools
import json
import os
import random
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

from pliant_core.fuzz import FUZZ_PARAMS, Variant, parse_targets, shift_stamp, variants
from pliant_nodes import conversions as cv
from pliant_nodes.interfaces import message_class, qos_profile, topic
from pliant_nodes.params import declare_table
from pliant_nodes.runtime import PliantNode, fqn_of, run

if TYPE_CHECKING:
    from rclpy.publisher import Publisher
    from rclpy.subscription import Subscription

DISCOVERY_S = 3.0  # Fast DDS announces a participant again every 3 s: by then the graph is known


class _Target:
    def __init__(self, name: str, topic_id: str) -> None:
        spec = topic(topic_id)
        self.name, self.id, self.cls, self.qos = name, topic_id, message_class(spec.type), qos_profile(spec.qos)
        self.sample: Any = None
        self.sample_s = 0.0
        self.sub: Subscription | None = None


class Fuzzer(PliantNode):
    def __init__(self, **node_options: Any) -> None:
        super().__init__("pliant_fuzzer", **node_options)
        self.p = declare_table(self, FUZZ_PARAMS)
        self.targets = [_Target(n, i) for n, i in parse_targets(self.p.topics)]
        for t in self.targets:
            qos = qos_profile(topic(t.id).qos)
            qos.depth = 1
            t.sub = self.create_subscription(t.cls, t.name, functools.partial(self.on_sample, t), qos)
        self.t0 = self.steady_s()
        self.phase = "wait"
        self.go_at = 0.0
        self.current = 0
        self.pub: Publisher | None = None
        self.queue: list[Variant] = []
        self.match_until = 0.0
        self.sent: list[dict[str, Any]] = []
        self.unsendable = 0
        self.unmatched: list[str] = []
        self.skipped: list[str] = []
        self.timer = self.create_timer(self.p.gap_s, self.tick, clock=self.steady)
        self.get_logger().info(f"fuzzing {len(self.targets)} topics once samples arrive: "
                               f"{', '.join(t.name for t in self.targets) or 'none'}")

    def on_sample(self, t: _Target, msg: Any) -> None:
        if self.pub is not None and self.current < len(self.targets) and self.targets[self.current] is t:
            return  # while this topic is fuzzed, what arrives may be our own
        t.sample, t.sample_s = msg, self.steady_s()

    def tick(self) -> None:
        now = self.steady_s()
        if self.phase == "wait":
            # A topic nobody publishes on is fuzzed from its default message without waiting for
            # it, once the graph is up: DISCOVERY_S after the first genuine sample of any topic.
            first = min((t.sample_s for t in self.targets if t.sample is not None), default=None)
            up = first is not None and now - first >= DISCOVERY_S
            have = all(t.sample is not None or (up and self.count_publishers(t.name) == 0) for t in self.targets)
            if have or now - self.t0 >= self.p.wait_s:
                missing = [t.name for t in self.targets if t.sample is None]
                if missing:
                    self.get_logger().warning(f"no genuine sample within {self.p.wait_s:g} s on "
                                              f"{', '.join(missing)}: fuzzing their default message")
                self.phase, self.go_at = "armed", now + self.p.start_after_s
        elif self.phase == "armed" and now >= self.go_at:
            self.phase = "topics"
            self.begin_topic(now)
        elif self.phase == "topics":
            self.step(now)

    def begin_topic(self, now: float) -> None:
        if self.current >= len(self.targets):
            self.finish()
            return
        t = self.targets[self.current]
        me = self.get_fully_qualified_name()
        if not any(fqn_of(i.node_name, i.node_namespace) != me for i in self.get_subscriptions_info_by_topic(t.name)):
            self.skipped.append(t.name)
            self.get_logger().info(f"{t.name}: no node subscribes to it here: skipped")
            self.current += 1
            self.begin_topic(now)
            return
        sample = cv.to_plain(t.sample if t.sample is not None else t.cls())
        rng = random.Random(self.p.seed * 7919 + self.current)
        limit = self.p.per_topic or None
        self.queue = variants(sample, rng, limit)
        self.pub = self.create_publisher(t.cls, t.name, t.qos)
        self.match_until = now + self.p.match_s

    def step(self, now: float) -> None:
        t, pub = self.targets[self.current], self.pub
        assert pub is not None  # begin_topic made it for the current topic
        if pub.get_subscription_count() == 0 and now < self.match_until:
            return
        if pub.get_subscription_count() == 0 and t.name not in self.unmatched:
            self.unmatched.append(t.name)
            self.get_logger().warning(f"{t.name}: no subscriber matched within {self.p.match_s:g} s; "
                                      "publishing anyway")
        if self.queue:
            v = self.queue.pop(0)
            data = v.data if v.stamp else shift_stamp(v.data, now - t.sample_s if t.sample is not None else 0.0)
            try:
                msg = cv.from_plain(t.cls, data)
                pub.publish(msg)
            except (TypeError, ValueError, AssertionError):
                self.unsendable += 1
                return
            self.sent.append({"topic": t.name, "variant": v.what, "wall_s": round(now - self.t0, 3)})
            return
        n = sum(1 for s in self.sent if s["topic"] == t.name)
        self.get_logger().info(f"fuzzed {t.name}: {n} bad messages")
        self.destroy_publisher(pub)
        self.pub = None
        self.current += 1
        self.begin_topic(now)

    def finish(self) -> None:
        self.phase = "done"
        self.timer.cancel()
        for t in self.targets:
            if t.sub is not None:
                self.destroy_subscription(t.sub)
        self.get_logger().info(f"fuzzing done: {len(self.sent)} bad messages on {len(self.targets)} topics, "
                               f"{self.unsendable} variants the types cannot hold")
        self.publish_metrics({"fuzz_variants_sent": len(self.sent), "fuzz_variants_unsendable": self.unsendable,
                              "fuzz_topics_unmatched": len(self.unmatched), "fuzz_topics_skipped": len(self.skipped)})
        run_dir = os.environ.get("PLIANT_RUN_DIR")
        if run_dir:
            report = {"sent": self.sent, "unmatched": self.unmatched, "skipped": self.skipped}
            Path(run_dir, "fuzz_sent.json").write_text(json.dumps(report, indent=1), encoding="utf-8")


def main(args: list[str] | None = None) -> int:
    return run(Fuzzer, args)


if __name__ == "__main__":
    sys.exit(main())
