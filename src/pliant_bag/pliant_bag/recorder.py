"""``recorder`` (package pliant_bag): records topics into a rosbag2 bag, bytes unchanged.

Subscribes with ``raw=True`` (no deserialisation) to every topic of the contract by default
(also inside namespaces), or to ``topics``, or to every topic in the graph (``all_topics``),
filtered by the ``include`` / ``exclude`` regular expressions; hidden topics (a name part
starting with ``_``) only when listed in ``topics``, as ``ros2 bag record``. It scans the graph every
``scan_period_s`` and picks up topics that appear later. Each topic is subscribed with the
QoS its publishers offer (reliable / transient_local only if they all are) — the contract's
topics in the recorder's namespace are subscribed at start-up with the contract's QoS, so
that a run is recorded from its first message — and its offered QoS profiles, type
definition and serialization format go into the bag. MCAP by default
(``storage: sqlite3`` too), optional zstd message compression, optional splitting by size or
duration (``split_size_mb``, ``split_duration_s``: one file each, one metadata.yaml); custom metadata
(``custom_data`` JSON: scenario, git revision, parameters). On SIGINT / SIGTERM the bag is
closed and valid; after SIGKILL ``scripts/pliant bag reindex`` recovers what reached the
disk: every complete chunk (MCAP) or everything up to the last commit (sqlite3: every 1,000
messages and every second).
Throughput: each callback also takes what else is already queued on its topic (up to
``take_batch`` messages: rclpy's executor takes one message per topic per wait, and under
load that wait, not the writing, limited the recorder), and on a stop request it goes on
taking queued messages until none has come for 0.5 s (at most ``stop_drain_s``), so a
backlog at the end of a run reaches the bag (with 0.15 s, a loaded suite run once closed the
bag on 475 of a 900-message burst: delivery had paused longer than that).
Messages the middleware reports lost are counted per topic — apart from those it reports
before the topic's first message, which were published before the recorder matched the
publisher (see :mod:`pliant_bag.losses`); final counts are logged, stored in the bag (custom
data ``pliant.counts``: recorded, lost, lost_before_first per topic) and published as run
metrics. With ``ready_topics``, it says ``bag_ready`` 1 in its metrics once each of those topics
has a message in the bag: the orchestrator holds a paused simulator until then, so the bag
holds the run from sim time 0.
"""

from __future__ import annotations

import json
import os
import re
import sys
from collections.abc import Callable
from datetime import datetime
from pathlib import Path
from typing import Any

from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.qos import QoSProfile

from pliant_bag.losses import LossLedger
from pliant_bag.qos import for_subscription, to_bag
from pliant_bag.writer import BagWriter
from pliant_core.contract import QosSpec, load_contract
from pliant_core.errors import ConfigError
from pliant_core.params import Param
from pliant_nodes.interfaces import message_class, qos_profile
from pliant_nodes.params import declare_table
from pliant_nodes.runtime import PliantNode, name_patterns, run, take_queued

RECORDER_PARAMS: dict[str, Param] = {
    "output": Param("", "bag directory to create (\"\" = <run dir>/bag, or ./bag_<time> outside a run)"),
    "storage": Param("mcap", "mcap | sqlite3", choices=("mcap", "sqlite3")),
    "compression": Param("none", "none | zstd (per message)", choices=("none", "zstd")),
    "topics": Param("", "comma-separated topic names to record (\"\" = every contract topic)"),
    "all_topics": Param(False, "record every topic in the graph, not only the contract's"),
    "include": Param("", "regular expression a topic name must match (\"\" = any)"),
    "exclude": Param("", "regular expression of topic names not to record"),
    "scan_period_s": Param(0.5, "how often the graph is scanned for new topics, s", 0.01, 60.0),
    "custom_data": Param("{}", "JSON object of custom metadata stored in the bag (string values)"),
    "depth": Param(1000, "subscription queue depth per topic", 1, 1000000),
    "split_size_mb": Param(0.0, "start a new file after this many MB (0 = one file)", 0.0, 1e6),
    "split_duration_s": Param(0.0, "start a new file after this much time, s (0 = one file)", 0.0, 1e7),
    "take_batch": Param(200, "messages taken per callback beyond the executor's one, from what is already queued "
                        "on that topic (0 = one per executor wait, as rclpy does)", 0, 100000),
    "ready_topics": Param("", "comma-separated topic names: metric bag_ready 1 once each has a message in the bag "
                          "(the orchestrator holds a paused simulator until then)"),
}


def contract_qos(spec: QosSpec) -> QoSProfile:
    q = qos_profile(spec)
    q.depth = max(q.depth, 1000)
    return q


def contract_matcher() -> re.Pattern[str]:
    """Graph names of the contract's topics: absolute ones as they are, relative ones in any namespace."""
    parts = []
    for t in load_contract().topics.values():
        parts.append(re.escape(t.name) if t.name.startswith("/") else f"(/[^/]+)*/{re.escape(t.name)}")
    return re.compile("^(" + "|".join(parts) + ")$")


class Recorder(PliantNode):
    stop_drain_s = 3.0
    stop_drain_idle_s = 0.5

    def __init__(self, **node_options: Any) -> None:
        super().__init__("recorder", **node_options)
        p = declare_table(self, RECORDER_PARAMS)
        try:
            custom = json.loads(p["custom_data"])
            if not isinstance(custom, dict):
                raise ValueError("not an object")
            self.include = re.compile(p["include"]) if p["include"] else None
            self.exclude = re.compile(p["exclude"]) if p["exclude"] else None
        except (ValueError, re.error) as exc:
            raise ConfigError(f"recorder: custom_data must be a JSON object and include/exclude valid regular "
                              f"expressions ({exc})") from None
        self.explicit = set(name_patterns(p.topics))
        self.all_topics = p.all_topics
        self.contract = contract_matcher()
        self.depth = p.depth
        self.take_batch = p.take_batch
        out = p.output
        if not out:
            run_dir = os.environ.get("PLIANT_RUN_DIR")
            out = str(Path(run_dir) / "bag") if run_dir else f"bag_{datetime.now():%Y%m%d-%H%M%S}"
        self.path = Path(out)
        self.writer = BagWriter(self.path, storage=p["storage"], compression=p["compression"],
                                custom={str(k): str(v) for k, v in custom.items()},
                                split_size_bytes=int(p["split_size_mb"] * 1e6), split_duration_s=p["split_duration_s"])
        self.subs: dict[str, Any] = {}
        self.pending: dict[str, tuple[str, list[Any]]] = {}  # subscribed, no message yet
        self.losses = LossLedger()
        self.skipped: set[str] = set()
        self.closed = False
        self.subscribe_contract()
        # The readiness topics this bag must hold from their first message on: once each has
        # one, ``bag_ready`` (the orchestrator resumes a paused simulator only then — a loaded
        # run's recorder once matched the simulator 2.8 s of wall time after its resume, and
        # its bag lacked the state the planner planned from).
        self.ready_wait = {t for t in name_patterns(p.ready_topics) if self.wanted(t)}
        self.ready_said = False
        self._say_ready()
        self.scan_timer = self.create_timer(p.scan_period_s, self.scan)
        self.report_timer = self.create_timer(5.0, self.report)
        self.flush_timer = self.create_timer(1.0, self.writer.flush)
        which = ", ".join(sorted(self.explicit)) if self.explicit else (
            "every topic" if self.all_topics else "every contract topic")
        self.get_logger().info(f"recording into {self.path} ({p['storage']}): {which}")
        self.scan()

    def wanted(self, name: str) -> bool:
        if self.explicit:
            ok = name in self.explicit
        elif any(part.startswith("_") for part in name.split("/")):
            ok = False  # hidden (as ros2 bag record): e.g. graph_reannounce, which never carries data
        elif self.all_topics:
            ok = not name.endswith(("/rosout", "/parameter_events"))
        else:
            ok = bool(self.contract.match(name))
        if ok and self.include is not None and not self.include.search(name):
            ok = False
        return ok and not (self.exclude is not None and self.exclude.search(name))

    def subscribe_contract(self) -> None:
        """Subscribe at once to the wanted contract topics in this namespace, with the
        contract's QoS (so nothing waits for discovery of publishers); namespaced copies and
        other topics are found by :meth:`scan`."""
        for spec in load_contract().topics.values():
            name = self.resolve_topic_name(spec.name)
            if name in self.subs or not self.wanted(name):
                continue
            qos = contract_qos(spec.qos)
            self.start_recording(name, spec.type, [qos], qos)

    def start_recording(self, name: str, msgtype: str, offered: list[QoSProfile], qos: QoSProfile) -> bool:
        """Subscribe; the topic enters the bag with its first message (no empty topics)."""
        try:
            cls = message_class(msgtype)
        except (ImportError, AttributeError, ValueError):
            cls = None
        if cls is None or msgtype not in self.writer.store.fielddefs:
            self.skipped.add(name)
            self.get_logger().warning(f"not recording {name}: type {msgtype} is unknown here")
            return False
        self.pending[name] = (msgtype, [to_bag(q) for q in offered])
        events = SubscriptionEventCallbacks(message_lost=self.lost_callback(name))
        self.subs[name] = self.create_subscription(cls, name, self.message_callback(name), qos, raw=True,
                                                   event_callbacks=events)
        self.get_logger().info(f"recording {name} [{msgtype}]")
        return True

    def scan(self) -> None:
        for name, types in self.get_topic_names_and_types():
            if name in self.subs or name in self.skipped or not self.wanted(name):
                continue
            infos = self.get_publishers_info_by_topic(name)
            if not infos:
                continue  # no publisher yet: its QoS is unknown; try again on the next scan
            offered = [i.qos_profile for i in infos]
            self.start_recording(name, types[0], offered, for_subscription(offered, self.depth))

    def message_callback(self, topic: str) -> Callable[..., None]:  # (bytes, message info)
        def callback(data: bytes, info: dict[str, Any]) -> None:
            self.on_message(topic, data, info)
            self.take_queued(topic)

        return callback

    def take_queued(self, topic: str) -> None:
        """Take and record what is already queued on ``topic`` (at most ``take_batch``)."""
        sub = self.subs.get(topic)
        if sub is not None:
            for data, info in take_queued(sub, self.take_batch):
                self.on_message(topic, data, info)

    @property
    def drain_progress(self) -> int:
        return self.losses.totals()[0]

    def lost_callback(self, topic: str) -> Callable[[Any], None]:
        return lambda info: self.on_lost(topic, info)

    def _say_ready(self) -> None:
        if not self.ready_wait and not self.ready_said:
            self.ready_said = True
            self.publish_metrics({"bag_ready": 1.0})

    def on_message(self, topic: str, data: bytes, info: dict[str, Any] | None = None) -> None:
        if self.closed:
            return
        if topic in self.pending:
            self.writer.add(topic, *self.pending.pop(topic))
            if topic in self.ready_wait:
                self.ready_wait.discard(topic)
                self._say_ready()
        self.writer.write(topic, self.get_clock().now().nanoseconds, data)
        sequence = (info or {}).get("publication_sequence_number")
        self.losses.message(topic, int(sequence) if sequence else None)

    def on_lost(self, topic: str, info: Any) -> None:
        self.losses.lost(topic, int(getattr(info, "total_count_change", 0)))

    def report(self) -> None:
        n, lost, _ = self.losses.totals()
        self.get_logger().info(f"{n} messages on {len(self.subs)} topics{f', {lost} LOST' if lost else ''}")
        self.publish_metrics({"bag_messages": n, "bag_messages_lost": lost})

    def close(self) -> None:
        if self.closed:
            return
        self.closed = True
        counts = self.losses.as_dict()
        self.writer.set_custom("pliant.counts", json.dumps(counts))
        self.writer.close()
        n, lost, early = self.losses.totals()
        lines = [f"  {t}: {c['recorded']}" + (f" ({c['lost']} lost)" if c["lost"] else "")
                 + (f" ({c['lost_before_first']} before the recorder matched)" if c["lost_before_first"] else "")
                 for t, c in counts.items()]
        print(f"[recorder] bag {self.path} closed: {n} messages, {lost} lost"
              + (f", {early} before the first message" if early else "") + "\n" + "\n".join(lines), flush=True)

    def destroy_node(self) -> None:
        self.close()
        super().destroy_node()


def main(args: list[str] | None = None) -> int:
    # SingleThreadedExecutor: the EventsExecutor took 2x more messages per second, but under an
    # 8 kHz backlog it did not return to the loop after SIGINT, and the bag stayed unclosed; it
    # also does not pass the message info (publication sequence numbers) the loss ledger needs.
    return run(Recorder, args)


if __name__ == "__main__":
    sys.exit(main())
