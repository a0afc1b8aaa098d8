"""The orchestrator's window on the graph: node presence, topic traffic, metrics, sim time,
and the endpoints (publishers, subscriptions, services) the run's nodes opened.

One rclpy node in its own context on the run's domain, spun in a background thread. It
subscribes raw (no deserialisation) to the readiness topics until each has delivered its
first message, and for the whole run to the metrics and status topics of the contract (and
to /clock when the run ends on sim time).
"""

from __future__ import annotations

import os
import socket
import threading
import time
from collections.abc import Callable, Iterable, Mapping
from typing import Any

import rclpy
from diagnostic_msgs.msg import DiagnosticStatus
from rclpy.context import Context
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message

from pliant_core.contract import Contract, TopicSpec, same_run
from pliant_core.graph_audit import Endpoint
from pliant_nodes.interfaces import message_class, qos_profile
from pliant_nodes.runtime import UNSEEN_CALLER

_RELIABILITY = {ReliabilityPolicy.RELIABLE: "reliable", ReliabilityPolicy.BEST_EFFORT: "best_effort"}
_DURABILITY = {DurabilityPolicy.VOLATILE: "volatile", DurabilityPolicy.TRANSIENT_LOCAL: "transient_local"}


def call_while_unseen(call: Callable[[], tuple[bool, str]], timeout_s: float, pause_s: float = 0.1,
                      clock: Callable[[], float] = time.monotonic,
                      sleep: Callable[[float], None] = time.sleep) -> tuple[bool, str]:
    """``call()`` until it is not refused for a caller its server has not discovered yet
    (a reason naming ``UNSEEN_CALLER``: a restricted service's check by discovery), at most
    ``timeout_s`` in all, ``pause_s`` apart; the last answer, saying how many calls it took."""
    deadline = clock() + timeout_s
    tries = 1
    ok, message = call()
    while not ok and UNSEEN_CALLER in message and clock() + pause_s < deadline:
        sleep(pause_s)
        tries += 1
        ok, message = call()
    if tries > 1:
        message = f"{message} (after {tries} calls: the server did not see this client at first)"
    return ok, message


# A service request (a Trigger call, a parameter request) with no answer this long after it
# was sent is sent again.
RESEND_AFTER_S = 2.0


def first_answer(send: Callable[[], Any], wait: Callable[[float], object], timeout_s: float,
                 resend_after_s: float = RESEND_AFTER_S,
                 clock: Callable[[], float] = time.monotonic) -> tuple[Any | None, int]:
    """The first answer to a service request (``send()`` sends one and gives its future), and
    how many requests were sent: with no answer ``resend_after_s`` after the last one, the
    request is sent again, the earlier ones still awaited (whichever answer comes first is
    taken); (None, n) after ``timeout_s``. A server whose response writer has not yet matched
    this client's response reader drops its answer (rmw: "failed to send response
    (timeout)"): a refused first /sim/resume of a run was never answered, and the run failed
    10 s later. Calls are therefore at least once: a service called so must be idempotent."""
    futures = [send()]
    deadline = clock() + timeout_s
    resend_at = clock() + resend_after_s
    while True:
        for future in futures:
            if future.done():
                return future.result(), len(futures)
        now = clock()
        if now >= deadline:
            return None, len(futures)
        if now >= resend_at:
            futures.append(send())
            resend_at = now + resend_after_s
        wait(0.01)


class GraphMonitor:
    def __init__(self, domain_id: int, contract: Contract, watch_topics: Iterable[tuple[str, str]] = (),
                 *, watch_clock: bool = False, run_id: str = "", liveness: Iterable[tuple[str, str]] = (),
                 device_status: Iterable[tuple[str, str]] = ()) -> None:
        self.context = Context()
        rclpy.init(context=self.context, domain_id=domain_id, args=[])
        self.node = Node("pliant_orchestrator", context=self.context,
                         start_parameter_services=False, enable_rosout=False)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.lock = threading.Lock()
        self.counts: dict[str, int] = {}
        self.metrics: dict[str, dict[str, float]] = {}
        self.status: dict[str, tuple[bool, str]] = {}
        self.sim_time_s: float | None = None
        self.new_data = threading.Event()
        self.run_id = run_id  # metrics and status stamped with another run's id are not counted
        self.foreign: dict[str, int] = {}  # run id → messages ignored
        self._subs: list[Any] = []
        self._retire: list[Any] = []  # readiness watchers that have seen their first message
        self._clients: dict[str, Any] = {}
        for topic_id, name in watch_topics:
            self._watch(contract.topic(topic_id), name)
        self._subscribe(contract.topic("run_metrics"), self._on_metrics)
        self._subscribe(contract.topic("run_status"), self._on_status)
        # The run's state across hosts: ours published, the other orchestrators' followed.
        self.host = f"orchestrator@{socket.gethostname()}:{os.getpid()}"
        self.run_states: dict[str, tuple[bool, str]] = {}  # other orchestrator → (ok, message)
        state = contract.topic("run_state")
        self._state_pub = self.node.create_publisher(message_class(state.type), state.name, qos_profile(state.qos))
        self._subscribe(state, self._on_run_state)
        self.last_seen: dict[str, float] = {}  # liveness topic → monotonic time of its last message
        for topic_id, name in liveness:  # (created here: never under the spinning executor)
            self._watch_liveness(contract.topic(topic_id), name)
        self.device_status: dict[str, dict[str, str]] = {}  # status topic → its last level and message
        for topic_id, name in device_status:
            self._subscribe_named(contract.topic(topic_id), name, self._status_keeper(name))
        if watch_clock:
            spec = contract.topic("clock")
            qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT)
            self._subs.append(self.node.create_subscription(message_class(spec.type), spec.name, self._on_clock, qos))
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        try:
            while self.context.ok():
                self.executor.spin_once(timeout_sec=0.05)
                if self._retire:
                    # Here, between two spins of this thread: never under the spinning executor.
                    for sub in self._retire:
                        self._subs.remove(sub)
                        self.node.destroy_subscription(sub)
                    self._retire.clear()
        except (ExternalShutdownException, KeyboardInterrupt):
            pass
        except Exception:  # context torn down under us at shutdown
            if self.context.ok():
                raise

    def _watch(self, spec: TopicSpec, name: str) -> None:
        """Count messages on ``name`` (a resolved name of contract topic ``spec``)."""

        def on_msg(_raw: bytes, topic_id: str = name) -> None:
            with self.lock:
                n = self.counts[topic_id] = self.counts.get(topic_id, 0) + 1
            if n == 1:
                # Only the first message matters (readiness): the subscription is then dropped —
                # taking every message of a few 100 Hz streams for the whole run cost the
                # orchestrator several % of a core (and woke the supervising loop for each).
                self._retire.append(sub)
                self.new_data.set()

        qos = qos_profile(spec.qos)
        # Best-effort matches both reliable and best-effort publishers.
        qos.reliability = ReliabilityPolicy.BEST_EFFORT
        sub = self.node.create_subscription(message_class(spec.type), name, on_msg, qos, raw=True)
        self._subs.append(sub)

    def _subscribe(self, spec: TopicSpec, cb: Any) -> None:
        cls = message_class(spec.type)

        def on_raw(raw: bytes) -> None:
            cb(deserialize_message(raw, cls))
            self.new_data.set()

        self._subs.append(self.node.create_subscription(cls, spec.name, on_raw, qos_profile(spec.qos), raw=True))

    def _subscribe_named(self, spec: TopicSpec, name: str, cb: Any) -> None:
        cls = message_class(spec.type)

        def on_raw(raw: bytes) -> None:
            cb(deserialize_message(raw, cls))

        self._subs.append(self.node.create_subscription(cls, name, on_raw, qos_profile(spec.qos), raw=True))

    def _status_keeper(self, name: str) -> Any:
        levels = {0: "OK", 1: "WARN", 2: "ERROR", 3: "STALE"}

        def keep(msg: Any) -> None:
            level = msg.level[0] if isinstance(msg.level, bytes) else int(msg.level)
            with self.lock:
                self.device_status[name] = {"level": levels.get(level, str(level)), "message": msg.message,
                                            "node": msg.name}

        return keep

    def _own(self, msg: Any) -> bool:
        if same_run(msg.hardware_id, self.run_id):
            return True
        with self.lock:
            self.foreign[msg.hardware_id] = self.foreign.get(msg.hardware_id, 0) + 1
        return False

    def _on_metrics(self, msg: Any) -> None:
        if not self._own(msg):
            return
        values: dict[str, float] = {}
        for kv in msg.values:
            try:
                values[kv.key] = float(kv.value)
            except ValueError:
                continue
        with self.lock:
            self.metrics.setdefault(msg.name, {}).update(values)

    def _on_status(self, msg: Any) -> None:
        if not self._own(msg):
            return
        with self.lock:
            # DiagnosticStatus.level is a ROS ``byte``: bytes in Python, compare with the constant.
            self.status[msg.name] = (msg.level == DiagnosticStatus.OK, msg.message)

    def _on_run_state(self, msg: Any) -> None:
        if msg.name == self.host or not self._own(msg):
            return
        with self.lock:
            self.run_states[msg.name] = (msg.level == DiagnosticStatus.OK, msg.message)

    def publish_run_state(self, ok: bool, message: str) -> None:
        """This orchestrator's part of the run: ``started``, or ``ended: <reason>``."""
        self._state_pub.publish(DiagnosticStatus(level=DiagnosticStatus.OK if ok else DiagnosticStatus.ERROR,
                                                 name=self.host, message=message, hardware_id=self.run_id))

    def ended_elsewhere(self) -> tuple[str, bool, str] | None:
        """(orchestrator, ok, reason) of another host's orchestrator that ended this run."""
        with self.lock:
            for name, (ok, message) in self.run_states.items():
                if message.startswith("ended"):
                    return name, ok, message.removeprefix("ended").lstrip(": ")
        return None

    def _watch_liveness(self, spec: TopicSpec, name: str) -> None:
        """Keep the time of the newest message on ``name`` (an external node's periodic topic)."""

        def on_msg(_raw: bytes, topic: str = name) -> None:
            self.last_seen[topic] = time.monotonic()

        qos = qos_profile(spec.qos)
        qos.reliability = ReliabilityPolicy.BEST_EFFORT
        qos.depth = 1
        self._subs.append(self.node.create_subscription(message_class(spec.type), name, on_msg, qos, raw=True))

    def _on_clock(self, msg: Any) -> None:
        self.sim_time_s = msg.clock.sec + msg.clock.nanosec * 1e-9

    def node_names(self) -> set[str]:
        names = set()
        for name, ns in self.node.get_node_names_and_namespaces():
            names.add(f"{ns.rstrip('/')}/{name}")
        return names

    def node_name_counts(self) -> dict[str, int]:
        """How many nodes of each fully qualified name discovery sees (two runs on one domain
        show their shared names twice)."""
        counts: dict[str, int] = {}
        for name, ns in self.node.get_node_names_and_namespaces():
            fqn = f"{ns.rstrip('/')}/{name}"
            counts[fqn] = counts.get(fqn, 0) + 1
        return counts

    def endpoints(self, nodes: Mapping[str, tuple[str, ...]]) -> set[Endpoint]:
        """The publishers, subscriptions and service servers of the nodes ``nodes`` names
        (fully qualified name → the names the contract may list it under), as discovery
        sees them now."""
        out: set[Endpoint] = set()
        g = self.node
        for name, _types in g.get_topic_names_and_types():
            for kind, infos in (("publisher", g.get_publishers_info_by_topic(name)),
                                ("subscription", g.get_subscriptions_info_by_topic(name))):
                for i in infos:
                    fqn = f"{i.node_namespace.rstrip('/')}/{i.node_name}"
                    if fqn in nodes:
                        q = i.qos_profile
                        out.add(Endpoint(kind, name, i.topic_type, fqn, nodes[fqn], _RELIABILITY.get(q.reliability),
                                         _DURABILITY.get(q.durability)))
        for fqn, aliases in nodes.items():
            ns, _, node = fqn.rpartition("/")
            try:
                services = g.get_service_names_and_types_by_node(node, ns or "/")
            except Exception:  # the node has gone (or is not discovered yet): nothing to see
                continue
            out.update(Endpoint("server", name, types[0], fqn, aliases) for name, types in services if types)
        return out

    def call_trigger(self, name: str, timeout_s: float = 10.0) -> tuple[bool, str]:
        """Call the std_srvs/Trigger service ``name``: (success, message); (False, why) when it
        is not there or does not answer within ``timeout_s``. A request with no answer is sent
        again (:func:`first_answer`), and a refusal because the server does not see this client
        yet is called again (:func:`call_while_unseen`). The client lives as
        long as the node (destroyed under the spinning executor, its writer would be deleted
        from that thread)."""
        from std_srvs.srv import Trigger

        client = self._clients.get(name) or self._clients.setdefault(name, self.node.create_client(Trigger, name))
        if not client.wait_for_service(timeout_sec=timeout_s):
            return False, f"service {name} not available after {timeout_s:g} s"

        def once() -> tuple[bool, str]:
            # The executor thread completes the futures.
            result, sent = first_answer(lambda: client.call_async(Trigger.Request()), self.new_data.wait, timeout_s)
            if result is None:
                return False, f"service {name} did not answer within {timeout_s:g} s ({sent} requests sent)"
            again = f" (answered after {sent} requests: the first got no answer)" if sent > 1 else ""
            return bool(result.success), str(result.message) + again

        return call_while_unseen(once, timeout_s)

    def topic_count(self, name: str) -> int:
        """Messages seen so far on the resolved topic ``name``."""
        with self.lock:
            return self.counts.get(name, 0)

    def flat_metrics(self) -> dict[str, float]:
        """All nodes' metrics in one flat map (a later value of the same key wins)."""
        with self.lock:
            out: dict[str, float] = {}
            for values in self.metrics.values():
                out.update(values)
            return out

    def completed(self, node_fqn: str) -> tuple[bool, str] | None:
        with self.lock:
            return self.status.get(node_fqn)

    def close(self, timeout_s: float = 10.0) -> bool:
        """Stop the spin thread, then destroy the node in this one; False when DDS did not
        finish within ``timeout_s`` (then left to the process's exit).

        Order and bound both matter: destroyed under a spinning executor, the node's last
        writers were deleted from the executor thread, holding the GIL; and Fast DDS 2.14 can
        deadlock between discovery's participant removal (all nodes had just exited) and its
        timer thread — once it hung a CI run's orchestrator after the run was over."""
        done = threading.Event()

        def teardown() -> None:
            try:
                rclpy.try_shutdown(context=self.context)
                self._thread.join(timeout=2.0)
                self.node.destroy_node()
            finally:
                done.set()

        threading.Thread(target=teardown, name="monitor-teardown", daemon=True).start()
        return done.wait(timeout_s)
