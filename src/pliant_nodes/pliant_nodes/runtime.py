"""Common node life cycle: init, spin until shutdown or a requested exit, clean teardown.

SIGINT and SIGTERM end the spin loop (checked between ``spin_once`` calls, 0.1 s apart), then
the executor, the node and the context are shut down in that order and the process exits 0 —
no traceback on Ctrl-C. rclpy's own signal handlers are not installed (see ``run``); a second
signal raises ``KeyboardInterrupt``, which ends the node quietly too.
"""

from __future__ import annotations

import faulthandler
import math
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar, Generic, TypeVar

import rclpy
from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
from geometry_msgs.msg import PolygonStamped
from rclpy._rclpy_pybind11 import RCLError
from rclpy.clock import Clock, ClockType, ROSClock
from rclpy.exceptions import (
    InvalidHandle,
    InvalidParameterTypeException,
    InvalidParameterValueException,
    ParameterException,
)
from rclpy.executors import Executor, ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from rclpy.subscription import Subscription

from pliant_core import checkpoint
from pliant_core.contract import same_run
from pliant_core.errors import InputError
from pliant_core.pacing import ClockPeriod
from pliant_core.stamps import time_problem
from pliant_nodes import conversions as cv
from pliant_nodes.interfaces import contract_frame, publisher

if TYPE_CHECKING:
    from builtin_interfaces.msg import Time
    from geometry_msgs.msg import PointStamped
    from std_msgs.msg import Header

N = TypeVar("N", bound="PliantNode")
T = TypeVar("T")
# Set when any node of this process asks to exit: the spin loop then looks at which (looking at
# every node after each callback cost a 36-node container 3 % of its time).
_EXIT_REQUESTED = threading.Event()
TEARDOWN_DUMP_S = 3.0  # a teardown longer than this writes every thread's stack to stderr
# rclpy/DDS teardown (after the node's own: traces, bags, final metrics) longer than this ends
# the process by SIGALRM at its default action — the kernel's, so it works while a C++ call
# holds the GIL, as one rcl_node_fini did under load until the orchestrator's SIGKILL. The
# orchestrator counts that exit as clean (summary: teardown_watchdog).
TEARDOWN_WATCHDOG_S = 4
_TEARDOWN = threading.Event()  # set while run_nodes tears its nodes down
UNKNOWN_NODE = "_NODE_NAME_UNKNOWN_"  # rmw's node name for an endpoint whose participant is not yet known
# Discovery names a process's endpoints (which node owns each) from what its participant
# announces on ros_discovery_info whenever its entities change (reliable, transient local).
# Under load a respawned shape controller's publisher stayed unnamed at a respawned simulator
# for over 7 s, the rest of the task — its CommanderGuard refuses commands while a publisher
# is unnamed, so the fingers were held: an announcement lost on the way waits for Fast DDS's
# reliable repair (a heartbeat every 3 s). A fresh announcement to peers that have matched
# goes out at once, so each node process announces its entities again this long (wall time)
# after it starts spinning (:func:`reannounce_entities`).
REANNOUNCE_AFTER_S = (1.0, 2.0, 4.0)
CLOCK_JUMP_S = 5.0  # a /clock this far ahead of the last one taken (or any behind it) is a jump
CLOCK_SETTLE_S = 1.0  # wall time a jumped /clock must keep to its new timeline to be followed


class ThrottledLogger:
    """A node's logger whose ``throttle_duration_sec`` costs microseconds when it holds back.

    rclpy's logger finds its caller's source line (``inspect``, several ``realpath`` calls) on
    every call of an enabled severity, before a throttle may drop it: 1–4 ms per held-back
    warning on the project's test machine. A node that warns per bad message (fuzzed input, a
    stranger's commands, a stale estimate) spent that much per message and fell behind its own
    loop. Here a throttled call is keyed by its call site (code object and line), checked
    against a steady clock, and only a message that is logged reaches rclpy — saying how many
    like it were held back since. Each severity reaches rclpy from its own line here, so the
    location rclpy records (file and line, shown only by a custom console format) is this
    class's. ``throttle_duration_sec`` is the only keyword taken (TypeError for another).
    """

    def __init__(self, inner: Any, clock: Callable[[], float] = time.monotonic) -> None:
        self._inner, self._clock = inner, clock
        self._last: dict[tuple[Any, int], float] = {}
        self._held: dict[tuple[Any, int], int] = {}

    def _text(self, message: str, kwargs: dict[str, Any]) -> str | None:
        """The message to log now, or None when its call site's throttle holds it back."""
        unknown = sorted(set(kwargs) - {"throttle_duration_sec"})
        if unknown:
            raise TypeError(f"log call: only throttle_duration_sec is taken, got {unknown}")
        period = kwargs.get("throttle_duration_sec")
        if period is None:
            return message
        caller = sys._getframe(2)  # _text ← warning (or another severity) ← the call site
        key = (caller.f_code, caller.f_lineno)
        now = self._clock()
        last = self._last.get(key)
        if last is not None and now - last < float(period):
            self._held[key] = self._held.get(key, 0) + 1
            return None
        self._last[key] = now
        held = self._held.pop(key, 0)
        return f"{message} ({held} more like it held back in {float(period):g} s)" if held else message

    def debug(self, message: str, **kwargs: Any) -> bool:
        text = self._text(message, kwargs)
        return text is not None and bool(self._inner.debug(text))

    def info(self, message: str, **kwargs: Any) -> bool:
        text = self._text(message, kwargs)
        return text is not None and bool(self._inner.info(text))

    def warning(self, message: str, **kwargs: Any) -> bool:
        text = self._text(message, kwargs)
        return text is not None and bool(self._inner.warning(text))

    def warn(self, message: str, **kwargs: Any) -> bool:
        text = self._text(message, kwargs)
        return text is not None and bool(self._inner.warning(text))

    def error(self, message: str, **kwargs: Any) -> bool:
        text = self._text(message, kwargs)
        return text is not None and bool(self._inner.error(text))

    def fatal(self, message: str, **kwargs: Any) -> bool:
        text = self._text(message, kwargs)
        return text is not None and bool(self._inner.fatal(text))

    def __getattr__(self, name: str) -> Any:
        return getattr(self._inner, name)


def read_polygon(raw: bytes) -> PolygonStamped:
    """A serialized ``geometry_msgs/PolygonStamped`` (read only when used: see the planners)."""
    from rclpy.serialization import deserialize_message

    return deserialize_message(raw, PolygonStamped)


class ClockWork:
    """Periodic work of one node on sim time, run from /clock (:meth:`PliantNode.create_periodic`)."""

    def __init__(self, node: Node, period_s: float, callback: Callable[[], None]) -> None:
        self.node, self.callback = node, callback
        self.period = ClockPeriod(period_s)
        self.cancelled = False

    def cancel(self) -> None:
        self.cancelled = True

    def is_canceled(self) -> bool:
        return self.cancelled

    def run_if_due(self) -> None:
        if not self.cancelled and self.period.due(self.node.get_clock().now().nanoseconds):
            self.callback()


_CLOCK_WORK: list[ClockWork] = []  # this process's periodic work on sim time, in creation order


def run_clock_periods() -> None:
    """Run the periodic work that has come due on its node's clock.

    Called after a /clock message was taken: in a container one subscription sets every node's
    clock (:func:`share_clocks`).
    """
    for work in list(_CLOCK_WORK):
        work.run_if_due()


class LatestRaw(Generic[T]):
    """The newest bytes of a raw subscription, made a message only when used.

    For inputs that come faster than a node uses them (a planner reading 100 Hz states at
    10 Hz): ``put`` is the subscription's callback and only keeps the bytes; ``take`` decodes
    the newest once — None when nothing new came or it did not decode (warned, throttled, by
    :meth:`PliantNode.decoded`)."""

    def __init__(self, node: PliantNode, read: Callable[[bytes], T], what: str) -> None:
        self.node, self.read, self.what = node, read, what
        self.raw: bytes | None = None

    def put(self, raw: bytes) -> None:
        self.raw = raw

    def take(self) -> T | None:
        raw, self.raw = self.raw, None
        return None if raw is None else self.node.decoded(raw, self.read, self.what)


class PliantNode(Node):
    """A Node that can ask to end the process and report run metrics and completion.

    ``executor_kind`` is the executor its process spins (:func:`make_executor`); keyword
    arguments go to rclpy's ``Node`` (a container passes each node its own ``cli_args``).
    """

    executor_kind: ClassVar[str] = "single"
    # On a stop request keep spinning while ``drain_progress`` still moves (up to this long, s): a
    # recorder takes what is queued. 0 = stop at once.
    stop_drain_s: ClassVar[float] = 0.0
    # ... and the drain ends once ``drain_progress`` has not moved for this long, s.
    stop_drain_idle_s: ClassVar[float] = 0.15

    def __init__(self, name: str, **kwargs: object) -> None:
        super().__init__(name, **kwargs)  # type: ignore[arg-type]
        self._throttled_logger = ThrottledLogger(super().get_logger())
        self.exit_code: int | None = None
        # The run this node belongs to (the orchestrator sets it): stamped on every metrics and
        # status message (``hardware_id``), so that another run on the domain is not counted.
        self.run_id = os.environ.get("PLIANT_RUN_ID", "")
        self._metrics_pub = publisher(self, "run_metrics")
        self._status_pub = publisher(self, "run_status")
        self._guard_clock()

    def get_logger(self) -> Any:
        """This node's logger; throttled calls are cheap when held back (:class:`ThrottledLogger`)."""
        return getattr(self, "_throttled_logger", None) or super().get_logger()

    def _guard_clock(self) -> None:
        """A /clock message that is no time (negative seconds, nanoseconds ≥ 1e9) is dropped
        with a warning: rclpy's time source raises on it inside the executor, which ends the
        node (a negative /clock used to stop every sim-time node of a run). So is one that jumps
        backwards or more than ``CLOCK_JUMP_S`` ahead of the last one taken: a single far-future
        /clock moved every sim-time node's clock 1e6 s ahead (each estimate then looked stale).
        A jump that stays — a new timeline for ``CLOCK_SETTLE_S`` of wall time, as after a
        simulator reset — is followed, with a warning."""
        sub = getattr(getattr(self, "_time_source", None), "_clock_sub", None)
        if sub is None or getattr(sub, "_pliant_guarded", False):
            return
        inner = sub.callback
        state: dict[str, Any] = {"last": None, "pending": None}

        def guarded(msg: Any) -> None:
            c = msg.clock
            if c.sec < 0 or not 0 <= c.nanosec < 1_000_000_000:
                self.get_logger().warning(f"ignored /clock {c.sec} s {c.nanosec} ns: not a time",
                                          throttle_duration_sec=2.0)
                return
            t = c.sec * 1_000_000_000 + c.nanosec
            last = state["last"]
            jump = int(CLOCK_JUMP_S * 1e9)
            if last is None or last <= t <= last + jump:
                state["last"], state["pending"] = t, None
                inner(msg)
                run_clock_periods()
                return
            now = self.steady_s()
            pending = state["pending"]
            if pending is None or not pending[1] <= t <= pending[1] + jump:
                state["pending"] = (now, t)
                self.get_logger().warning(f"ignored /clock {t * 1e-9:.3f} s: a jump from {last * 1e-9:.3f} s",
                                          throttle_duration_sec=2.0)
                return
            state["pending"] = (pending[0], t)
            if now - pending[0] < CLOCK_SETTLE_S:
                return
            self.get_logger().warning(f"/clock jumped from {last * 1e-9:.3f} s to {t * 1e-9:.3f} s and stayed "
                                      f"there for {CLOCK_SETTLE_S:g} s: following it")
            state["last"], state["pending"] = t, None
            inner(msg)
            run_clock_periods()

        sub.callback = guarded
        sub._pliant_guarded = True

    def decoded(self, raw: bytes, read: Callable[[bytes], T], what: str) -> T | None:
        """``read(raw)`` — a raw subscription's bytes made a message — or None, with a throttled
        warning naming ``what``, when they are no such message (the type support's own error)."""
        try:
            return read(raw)
        except Exception as exc:
            self.get_logger().warning(f"ignored {what}: undecodable ({exc})", throttle_duration_sec=2.0)
            return None

    def uses_sim_time(self) -> bool:
        return bool(self.get_parameter("use_sim_time").value)

    def create_periodic(self, period_s: float, callback: Callable[[], None]) -> Any:
        """Call ``callback`` every ``period_s`` of this node's clock; a handle with ``cancel()``.

        On sim time the calls are driven by /clock — each accepted /clock message of this
        process runs the periodic work that has come due (:class:`pliant_core.pacing.ClockPeriod`)
        — rather than by an rclpy timer: the EventsExecutor's timers do not follow sim time,
        and these nodes are to run on it. On wall time it is an rclpy timer.
        """
        if not self.uses_sim_time():
            return self.create_timer(period_s, callback)
        work = ClockWork(self, period_s, callback)
        _CLOCK_WORK.append(work)
        return work

    def frame_refused(self, header: Header, topic_id: str, what: str) -> bool:
        """True (and a throttled warning) when ``header.frame_id`` is not the frame the
        contract fixes for the topic: a pose in another frame must not be fused as if it
        were in this one (poses in ``map``, 1.5 mm off, were)."""
        want = contract_frame(topic_id)
        if want is None or header.frame_id == want:
            return False
        self.get_logger().warning(f"ignored {what}: frame {header.frame_id!r}, the contract says {want!r}",
                                  throttle_duration_sec=2.0)
        return True

    def stamp_refused(self, stamp: Time, what: str) -> bool:
        """True (and a throttled warning) when ``stamp`` may not be used: not a time, negative,
        or beyond the tolerance ahead of this node's clock (:mod:`pliant_core.stamps`)."""
        problem = time_problem(int(stamp.sec), int(stamp.nanosec), float(self.get_clock().now().nanoseconds) * 1e-9)
        if problem is None:
            return False
        self.get_logger().warning(f"ignored {what}: {problem}", throttle_duration_sec=2.0)
        return True

    def checked_point(self, msg: PointStamped, topic_id: str, what: str) -> tuple[float, Any] | None:
        """A PointStamped's (stamp s, point) once its stamp, frame and values pass; else None,
        with a throttled warning naming ``what`` and why."""
        if self.stamp_refused(msg.header.stamp, what) or self.frame_refused(msg.header, topic_id, what):
            return None
        try:
            point = cv.point_from_msg(msg)
        except InputError as exc:
            self.get_logger().warning(f"ignored {what}: {exc}", throttle_duration_sec=2.0)
            return None
        return cv.seconds_from_stamp(msg.header.stamp), point

    @property
    def steady(self) -> Clock:
        """A steady (wall, monotonic) clock, for timeouts that must not follow sim time."""
        clock = getattr(self, "_steady", None)
        if clock is None:
            clock = self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        return clock

    def steady_s(self) -> float:
        """Monotonic wall time, s: the steady clock's time, read without an rclpy call (a
        tenth of the cost; the simulator asks once per finger command)."""
        return time.monotonic()

    @property
    def drain_progress(self) -> int:
        """A count that grows while the node still has work queued (see ``stop_drain_s``)."""
        return 0

    def destroy_node(self) -> None:
        """The node's own teardown is done (subclasses call this last): from here on only
        rclpy/DDS work remains, bounded by the teardown watchdog."""
        _CLOCK_WORK[:] = [w for w in _CLOCK_WORK if w.node is not self]
        if _TEARDOWN.is_set() and threading.current_thread() is threading.main_thread():
            signal.signal(signal.SIGALRM, signal.SIG_DFL)
            signal.alarm(TEARDOWN_WATCHDOG_S)
        super().destroy_node()

    def request_exit(self, code: int = 0) -> None:
        """End spinning after the current callback; ``main`` returns ``code``."""
        self.exit_code = code
        _EXIT_REQUESTED.set()

    def publish_metrics(self, metrics: dict[str, float]) -> None:
        """Publish a flat name → number map (SI units in the names) for summary.json."""
        msg = DiagnosticStatus(level=DiagnosticStatus.OK, name=self.get_fully_qualified_name(),
                               hardware_id=self.run_id)
        msg.values = [KeyValue(key=k, value=repr(float(v))) for k, v in metrics.items()]
        self._metrics_pub.publish(msg)

    def report_status(self, ok: bool, message: str) -> None:
        """Signal that this node's task is complete (ok) or failed; a scenario may end on it."""
        level = DiagnosticStatus.OK if ok else DiagnosticStatus.ERROR
        self._status_pub.publish(
            DiagnosticStatus(level=level, name=self.get_fully_qualified_name(), message=message,
                             hardware_id=self.run_id)
        )

    def checkpoint_path(self) -> Path | None:
        """This node's checkpoint in the run directory (None outside an orchestrated run)."""
        run_dir = os.environ.get("PLIANT_RUN_DIR")
        return checkpoint.path_for(run_dir, self.get_fully_qualified_name()) if run_dir else None

    def save_checkpoint(self, state: dict[str, Any]) -> None:
        """Keep ``state`` for a respawned process of this node (:mod:`pliant_core.checkpoint`);
        a failed write is a warning, never the end of the node."""
        path = self.checkpoint_path()
        if path is None:
            return
        try:
            checkpoint.save(path, self.run_id, state)
        except (OSError, ValueError) as exc:
            self.get_logger().warning(f"checkpoint not written: {exc}", throttle_duration_sec=10.0)

    def load_checkpoint(self) -> dict[str, Any] | None:
        """The state an earlier process of this node kept in this run, or None (logged when a
        file was there but is not used)."""
        path = self.checkpoint_path()
        if path is None:
            return None
        state, why = checkpoint.load(path, self.run_id)
        if state is None and path.exists():
            self.get_logger().warning(f"starting fresh: {why}")
        return state

    def own_run(self, msg: DiagnosticStatus) -> bool:
        """Whether a metrics or status message comes from this node's run (or from a node
        that stamps no run id, e.g. a lab's own driver); another run's is ignored."""
        return same_run(msg.hardware_id, self.run_id)


def take_queued(sub: Subscription, limit: int) -> Iterator[tuple[Any, Any]]:
    """What is already queued on subscription ``sub`` — (message or raw bytes, message info)
    each — up to ``limit`` messages, without waiting: rclpy's executor takes one message per
    topic per wait, and under load that wait, not the work, limits a node that forwards every
    message (recorder, live-view bridge). Ends quietly on a subscription destroyed at teardown."""
    for _ in range(limit):
        try:
            with sub.handle:
                got = sub.handle.take_message(sub.msg_type, sub.raw)
        except InvalidHandle:
            return
        if got is None:
            return
        yield got


def name_patterns(text: str) -> list[str]:
    """``/a,/b_*`` → ["/a", "/b_*"]: a comma-separated list parameter (a ``commanders``-style
    one's allowed nodes, the recorder's topics), blanks dropped."""
    return [c.strip() for c in text.split(",") if c.strip()]


def fqn_of(name: str, namespace: str) -> str:
    return f"{namespace.rstrip('/')}/{name}"


def allowed_node(fqn: str, patterns: Sequence[str]) -> bool:
    import fnmatch

    return any(fnmatch.fnmatchcase(fqn, p) for p in patterns)


class CommanderGuard:
    """Only the nodes named in ``commanders`` may command on ``topic_name``: while discovery
    shows another publisher there, :meth:`refuses` is True (rclpy gives no publisher identity
    per message, so a stranger's commands cannot be told from the commander's). The publisher
    list is looked at only when the number of publishers changes (one count per command, about
    25 µs; with ``recheck_s`` > 0 at most one per that many seconds, for a command stream of
    thousands a second); each change of verdict is logged once."""

    def __init__(self, node: PliantNode, topic_name: str, commanders: str, what: str, recheck_s: float = 0.0) -> None:
        self.node, self.topic_name, self.what = node, topic_name, what
        self.patterns = name_patterns(commanders)
        self.foreign: list[str] = []
        self.refused = 0
        self.recheck_s = recheck_s
        self._count = -1
        self._checked_s = -math.inf
        self._named: list[str] = []
        # Endpoint GIDs seen named as commanders (``verified``), and those an earlier process of
        # this node verified (``trusted``, from its checkpoint): a respawned simulator once saw an
        # existing controller unnamed by discovery for 11 s and held the fingers all that time.
        self.verified: set[bytes] = set()
        self.trusted: set[bytes] = set()

    def check(self) -> list[str]:
        """The foreign publishers now (rechecked when their number changed)."""
        if not self.patterns:
            return []
        if self.recheck_s > 0:
            now = self.node.steady_s()
            if now - self._checked_s < self.recheck_s:
                return self.foreign
            self._checked_s = now
        n = self.node.count_publishers(self.topic_name)
        if n == self._count:
            return self.foreign
        self._count = n
        me = self.node.get_fully_qualified_name()
        found = []
        for info in self.node.get_publishers_info_by_topic(self.topic_name):
            gid = bytes(info.endpoint_gid)
            if info.node_name == UNKNOWN_NODE:
                if gid in self.trusted:
                    continue  # named a commander before this process restarted: the same endpoint
                # Discovery knows the endpoint but not yet its node (it names it a moment later,
                # without the count changing): refused until named, and looked at again.
                self._count = -1
                found.append("(a publisher discovery has not named yet)")
                continue
            fqn = fqn_of(info.node_name, info.node_namespace)
            if fqn != me and not allowed_node(fqn, self.patterns):
                found.append(fqn)
            elif fqn != me:
                self.verified.add(gid)
        found = sorted(set(found))
        log = self.node.get_logger()
        named = [f for f in found if not f.startswith("(")]
        if named and named != self._named:  # an unnamed endpoint alone is the normal moment of discovery
            log.error(f"{', '.join(named)} also publish(es) on {self.topic_name} (commanders: "
                      f"{', '.join(self.patterns)}): {self.what} held still, every command refused")
        elif self._named and not found:
            log.warning(f"only {', '.join(self.patterns)} command(s) {self.topic_name} again: commands accepted")
        self.foreign, self._named = found, named
        return found

    def refuses(self) -> bool:
        """Check, and count and log (throttled) a refused command when a stranger publishes."""
        if not self.check():
            return False
        self.refused += 1
        self.node.get_logger().warning(f"refused command on {self.topic_name}: foreign publisher(s) "
                                       f"{', '.join(self.foreign)}", throttle_duration_sec=1.0)
        return True


def service_clients_of(node: Node, service_name: str) -> list[str]:
    """The other nodes with a client on ``service_name``, as discovery sees them. Asks every
    node of the graph (milliseconds): for a rarely called service, not a hot path."""
    me = node.get_fully_qualified_name()
    out = []
    for name, ns in node.get_node_names_and_namespaces():
        fqn = fqn_of(name, ns)
        if fqn == me:
            continue
        try:
            clients = node.get_client_names_and_types_by_node(name, ns)
        except Exception:  # the node left the graph between the two calls
            continue
        if any(c == service_name for c, _ in clients):
            out.append(fqn)
    return sorted(set(out))


UNSEEN_CALLER = "caller not discovered yet"
"""Opens the reason of a call refused because discovery showed no client of the service: the
caller should call again (the orchestrator does, for a few seconds)."""


def call_refusal(node: Node, service_name: str, allowed: str) -> str | None:
    """Why a call of ``service_name`` is refused under ``allowed`` (comma-separated fully
    qualified names, fnmatch patterns; "" = any caller), or None to serve it.

    rclpy gives a service no caller identity, so the check is by discovery: while another node
    than the allowed ones has a client there, every call is refused. A call that arrives before
    discovery shows *any* client of the service (its caller's client is newer than the graph
    this node sees: milliseconds, up to a second on a loaded host) is refused at once, its
    reason opening with :data:`UNSEEN_CALLER`, so that the caller calls again: an unknown caller
    is never served, and the callback never waits."""
    patterns = name_patterns(allowed)
    if not patterns:
        return None
    clients = service_clients_of(node, service_name)
    if not clients:
        return (f"{UNSEEN_CALLER}: no client of {service_name} is in the graph this node sees, so the caller "
                f"cannot be checked against {allowed}; call again")
    strangers = [c for c in clients if not allowed_node(c, patterns)]
    if strangers:
        return f"{', '.join(strangers)} also call(s) {service_name} (allowed: {allowed})"
    return None


EXECUTORS = ("events", "single")


def make_executor(kind: str = "single") -> Executor:
    """The executor a node process spins: ``single`` (default) or ``events``.

    ``events`` is rclpy's EventsExecutor (C++ event queue), which every node of the shipped
    scenarios runs but the recorder (their class's ``executor_kind``; the finger driver, probe
    and fuzzer keep ``single``). The SingleThreadedExecutor rebuilds its
    wait set in Python on every spin: free-running at 1.0x on 2 cores the per-finger shape
    scenario (8 processes) ended at 0.72 of the radius RMS with it (commands 38 ms p50 / 229 ms
    p99 behind their state) and at 7.5e-5 with the EventsExecutor; the target planner spent 62 %
    of its time in that wait set (43 % of a core). The EventsExecutor's own timers do not follow
    sim time, so a node's sim-time periodic work is run from /clock instead
    (:meth:`PliantNode.create_periodic`): with rclpy timers, every node on the EventsExecutor
    had failed target_point (8.7 mm, goal 0.5 mm) and the serial-actuator needle run (the stage
    never driven) under load. It is spun with ``spin_once(timeout_sec=...)`` only: its
    ``spin()`` busy-loops and ignores signals in Jazzy. The recorder needs the message info,
    which the EventsExecutor does not pass. ``PLIANT_EXECUTOR`` in the environment overrides
    the choice for every node (to compare the two).
    """
    kind = os.environ.get("PLIANT_EXECUTOR") or kind  # empty = unset
    if kind not in EXECUTORS:
        raise ValueError(f"PLIANT_EXECUTOR must be one of {', '.join(EXECUTORS)}, got {kind!r}")
    if kind == "events":
        from rclpy.experimental import EventsExecutor

        return EventsExecutor()
    return SingleThreadedExecutor()


def run(factory: Callable[[], N], args: list[str] | None = None, *, executor_kind: str | None = None) -> int:
    """Create the node with ``factory`` and spin it on ``executor_kind`` (default: the node
    class's ``executor_kind``, see :func:`make_executor`); returns the process exit code."""
    kind = executor_kind or str(getattr(factory, "executor_kind", "single"))
    return run_nodes([("", factory)], args, executor_kind=kind)


def reannounce_entities(node: Node) -> None:
    """Have the process's participant announce its nodes and endpoints again: creating and
    destroying a publisher on a hidden topic (contract ``graph_reannounce``; no executor
    holds a publisher) makes rmw publish them on ros_discovery_info (there is no call for
    it). See ``REANNOUNCE_AFTER_S``."""
    node.destroy_publisher(publisher(node, "graph_reannounce"))


def share_clocks(nodes: Sequence[Node], shares: InputShares | None = None) -> int:
    """Let the nodes of one process that follow the same ``/clock`` topic share one
    subscription to it: the first node's time source sets every such node's clock, and the
    others' own subscriptions are destroyed. Nine composed finger controllers each took every
    /clock message (900 a second at 100 Hz), about as many callbacks as their states. Nodes on
    a remapped clock topic keep theirs. With ``shares``, the groups are kept there, so that
    the subscription moves to another member when its owner leaves the spin
    (:meth:`InputShares.leave`). Returns how many nodes now share another's."""
    first: dict[str, _SharedClock] = {}
    shared = 0
    for node in nodes:
        source = getattr(node, "_time_source", None)
        sub = getattr(source, "_clock_sub", None)
        if source is None or sub is None:
            continue
        clock = node.get_clock()
        group = first.setdefault(sub.topic_name, _SharedClock(node, source, sub))
        if group.owner is node or not isinstance(clock, ROSClock):
            continue
        source.detach_node()  # destroys this node's own /clock subscription
        group.source.attach_clock(clock)
        group.members.append(node)
        shared += 1
    if shares is not None:
        shares.clocks.extend(g for g in first.values() if g.members)
    return shared


class _SharedClock:
    """A /clock subscription of one node whose time source sets other nodes' clocks too."""

    def __init__(self, owner: Node, source: Any, sub: Subscription) -> None:
        self.owner, self.source, self.sub = owner, source, sub
        self.members: list[Node] = []  # the nodes whose clocks it sets besides the owner


class _SharedInput:
    """One raw subscription of a process that hands each sample to several nodes' callbacks."""

    def __init__(self, owner: Node, sub: Subscription, members: list[tuple[Node, Callable[[Any], None]]]) -> None:
        self.owner, self.sub, self.members = owner, sub, members

    def __call__(self, raw: bytes) -> None:
        failed: BaseException | None = None
        for _, callback in self.members:
            try:
                callback(raw)
            except Exception as exc:  # the others still get the sample, as with subscriptions of their own
                failed = failed or exc
        if failed is not None:
            raise failed


class InputShares:
    """The raw inputs the nodes of one process share (:meth:`share`), and who reads each."""

    def __init__(self) -> None:
        self.groups: list[_SharedInput] = []
        self.clocks: list[_SharedClock] = []  # filled by share_clocks(nodes, shares)

    def share(self, nodes: Sequence[Node]) -> int:
        """Let nodes that read the same topic raw, with the same type and QoS, share one
        subscription: the first such node's delivers each sample to every reader's callback,
        in the order the nodes were made, and the others' own subscriptions are destroyed. Nine
        composed finger controllers each took every 72-joint state from DDS: the simulator
        wrote each state to 37 readers, and each container's executor took it nine times.
        Only raw subscriptions whose callback takes the message alone are shared (a Python
        message is the node's to change; a callback with message info asks for its own
        subscription's). Returns how many subscriptions were folded into another's."""
        found: dict[tuple[Any, ...], list[tuple[Node, Subscription]]] = {}
        for node in nodes:
            for sub in list(node.subscriptions):
                if not sub.raw or sub._callback_type != Subscription.CallbackType.MessageOnly:
                    continue
                q = sub.qos_profile
                key = (sub.topic_name, sub.msg_type, q.history, q.depth, q.reliability, q.durability,
                       q.liveliness, *(d.nanoseconds for d in (q.deadline, q.lifespan, q.liveliness_lease_duration)))
                found.setdefault(key, []).append((node, sub))
        folded = 0
        for readers in found.values():
            if len(readers) < 2:
                continue
            owner, sub = readers[0]
            group = _SharedInput(owner, sub, [(node, s.callback) for node, s in readers])
            for node, s in readers[1:]:
                node.destroy_subscription(s)
                folded += 1
            sub.callback = group
            self.groups.append(group)
        return folded

    def leave(self, node: Node) -> None:
        """``node`` leaves the process's spin (it asked to exit): its callbacks get no more
        samples, and a subscription it held for others — a raw input, or the /clock that sets
        other nodes' sim time — is opened anew by the next reader. A node out of the spin no
        longer takes from its subscriptions: left there, the others' input (or clock) stops."""
        for clock in list(self.clocks):
            if node in clock.members:
                clock.members.remove(node)
            elif clock.owner is node:
                if clock.members:
                    old_sub, clock.owner = clock.sub, clock.members.pop(0)
                    # The owner's time source goes on setting the clocks; only its input moves.
                    clock.sub = clock.owner.create_subscription(old_sub.msg_type, old_sub.topic_name,
                                                                clock.source.clock_callback, old_sub.qos_profile)
                    clock.source._clock_sub = None  # not the leaving node's to destroy again
                    node.destroy_subscription(old_sub)
            if not clock.members:
                self.clocks.remove(clock)
        for group in list(self.groups):
            group.members = [(n, cb) for n, cb in group.members if n is not node]
            if group.owner is not node:
                continue
            if not group.members:
                self.groups.remove(group)
                continue
            old = group.sub
            group.owner = group.members[0][0]
            group.sub = group.owner.create_subscription(old.msg_type, old.topic_name, group, old.qos_profile, raw=True)
            node.destroy_subscription(old)


def run_nodes(factories: Sequence[tuple[str, Callable[[], PliantNode]]], args: list[str] | None = None, *,
              executor_kind: str = "single") -> int:
    """Create several nodes in this process (``(label, factory)`` each: a container, or one
    node with an empty label) and spin them on one executor until a stop is requested or every
    node has asked to exit. Returns the process exit code: 2 when a node cannot be created (bad
    configuration, named by its label), else the first non-zero code a node asked for, else 0.
    """
    # Our own signal handling, not rclpy's (see _StopRequest): rclpy's handler also shut the
    # context down under a node still being constructed (1 of 25 SIGINTed probes exited 1 on
    # "rcl node's context is invalid").
    stop = _StopRequest()
    try:
        rclpy.init(args=args if args is not None else sys.argv, signal_handler_options=SignalHandlerOptions.NO)
    except Exception as exc:  # malformed --ros-args: rcl's own message, no traceback
        print(f"[FATAL] cannot start: {exc}", file=sys.stderr, flush=True)
        stop.restore()
        return 2
    nodes: list[PliantNode] = []
    executor: Executor | None = None
    codes: list[int] = []
    try:
        for label, factory in factories:
            if stop.requested.is_set():
                return 0
            try:
                nodes.append(factory())
            except (ValueError, ParameterException, InvalidParameterValueException,
                    InvalidParameterTypeException) as exc:
                # Bad configuration (ConfigError, out-of-range parameter): a clear message, no traceback.
                print(f"[FATAL] cannot start{' ' + label if label else ''}: {exc}", file=sys.stderr, flush=True)
                return 2
        try:
            executor = make_executor(executor_kind)
        except ValueError as exc:  # a bad PLIANT_EXECUTOR
            print(f"[FATAL] cannot start: {exc}", file=sys.stderr, flush=True)
            return 2
        inputs = InputShares()
        shared = share_clocks(nodes, inputs)
        if shared:
            print(f"[INFO] container: {shared} of {len(nodes)} nodes take sim time from another node's /clock "
                  "subscription (one per topic in this process)", flush=True)
        folded = inputs.share(nodes)
        if folded:
            print(f"[INFO] container: {folded} raw subscriptions folded into {len(inputs.groups)} shared ones "
                  "(one per topic and QoS in this process)", flush=True)
        for node in nodes:
            executor.add_node(node)
        live = list(nodes)
        failures = 0
        context = rclpy.get_default_context()
        spin_start = time.monotonic()
        reannounce = list(REANNOUNCE_AFTER_S)
        while live and not stop.requested.is_set() and context.ok():
            try:
                executor.spin_once(timeout_sec=0.1)
                failures = 0
                if reannounce and time.monotonic() - spin_start >= reannounce[0]:
                    reannounce.pop(0)
                    reannounce_entities(live[0])
            except Exception as exc:
                # rclpy (Jazzy) can fail inside a take or a timer creation while the signal
                # handler is shutting the context down (RCLError, RuntimeError, an invalid
                # handle): once the context is down any such error just ends the loop. A failed
                # take that is not shutdown is logged and spinning goes on, unless it repeats
                # without end.
                if not rclpy.ok():
                    break
                if not isinstance(exc, (RCLError, RuntimeError)):
                    raise
                failures += 1
                if failures > 100:
                    raise
                live[0].get_logger().warning(f"spin failed ({exc}); continuing", throttle_duration_sec=5.0)
            if not _EXIT_REQUESTED.is_set():
                continue
            _EXIT_REQUESTED.clear()
            for node in [n for n in live if n.exit_code is not None]:
                codes.append(int(node.exit_code or 0))
                live.remove(node)
                inputs.leave(node)
                executor.remove_node(node)
                if len(nodes) > 1:
                    node.get_logger().info(f"finished (code {node.exit_code}); {len(live)} of "
                                           f"{len(nodes)} nodes of this process still running")
        drain_s = max((n.stop_drain_s for n in live), default=0.0)
        if drain_s > 0 and stop.requested.is_set() and context.ok():
            stop.extend(drain_s)
            _drain(executor, live, drain_s, max(n.stop_drain_idle_s for n in live))
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        # Should the teardown hang with the GIL held (the 2 s grace exit of _StopRequest then
        # cannot run either), faulthandler's own C thread writes every thread's stack to the
        # node's log before the orchestrator escalates (SIGTERM after 5 s): the evidence. One
        # needle_ekf on the EventsExecutor was SIGKILLed at a stop on a heavily loaded machine.
        faulthandler.dump_traceback_later(TEARDOWN_DUMP_S, exit=False)
        _TEARDOWN.set()  # node processes only: the nodes' destroy_node arms the teardown watchdog
        if executor is not None:
            try:
                # The executor lets go of the nodes' handles before they are destroyed (the
                # EventsExecutor holds them in C++).
                executor.shutdown(timeout_sec=1.0)
            except Exception as exc:
                print(f"[WARN] executor shutdown: {exc}", file=sys.stderr, flush=True)
        for node in nodes:
            try:
                signal.alarm(0)  # the node's own teardown (a bag's close) is not bounded, only rclpy's after it
                node.destroy_node()
            except Exception as exc:  # a race with the signal handler's shutdown: not worth a traceback
                print(f"[WARN] {node.get_name()}: teardown after shutdown: {exc}", file=sys.stderr, flush=True)
        shutdown_quietly()
        signal.alarm(0)  # teardown done: the watchdog is not needed
        _TEARDOWN.clear()
        faulthandler.cancel_dump_traceback_later()
        stop.restore()
    return next((c for c in codes if c), 0)


def _drain(executor: Executor, nodes: Sequence[PliantNode], budget_s: float, idle_s: float = 0.15) -> None:
    """Spin until the nodes' ``drain_progress`` has not moved for ``idle_s`` or ``budget_s`` is spent."""
    deadline = time.monotonic() + budget_s
    last, quiet_since = sum(n.drain_progress for n in nodes), time.monotonic()
    while time.monotonic() < deadline and time.monotonic() - quiet_since < idle_s:
        executor.spin_once(timeout_sec=0.05)
        now = sum(n.drain_progress for n in nodes)
        if now != last:
            last, quiet_since = now, time.monotonic()


class _StopRequest:
    """SIGINT / SIGTERM for a node process, taken by a thread of its own.

    Both signals are blocked before rclpy starts its threads (they inherit the mask), and one
    daemon thread waits for them with ``sigwait``: the first asks the spin loop to end (it looks
    between two ``spin_once`` calls, at most 0.1 s apart) and the loop tears down in order.

    A signal that arrives before this (the node process still importing) is caught too: the
    orchestrator's entry blocks both signals before it imports anything, and the pending one is
    taken here at once (see ``pliant_orchestrator.entry``). Should the loop still not have ended
    ``grace_s`` after the stop request, the process exits 0 from this thread without DDS
    teardown (logged) rather than wait for a SIGKILL; no run here has needed it.
    """

    SIGNALS = frozenset({signal.SIGINT, signal.SIGTERM})

    def __init__(self, grace_s: float = 2.0) -> None:
        self.requested = threading.Event()
        self.finished = threading.Event()
        self.grace_s = grace_s
        signal.pthread_sigmask(signal.SIG_BLOCK, self.SIGNALS)
        threading.Thread(target=self._wait, name="pliant-signals", daemon=True).start()

    def _wait(self) -> None:
        signal.sigwait(self.SIGNALS)
        t0 = time.monotonic()
        self.requested.set()
        while not self.finished.wait(0.05):
            if time.monotonic() - t0 > self.grace_s:
                print(f"[WARN] the executor did not return within {self.grace_s:g} s of the stop request: "
                      "exiting without DDS teardown", file=sys.stderr, flush=True)
                os._exit(0)

    def extend(self, seconds: float) -> None:
        """Allow the loop ``seconds`` more before the grace exit (a drain at the stop)."""
        self.grace_s += seconds

    def restore(self) -> None:
        """The loop has ended. The signals stay blocked: the process is about to exit, and an
        escalating SIGTERM still pending must not kill it with -15 on the way out."""
        self.finished.set()


def shutdown_quietly() -> None:
    """``rclpy.try_shutdown`` that tolerates losing a race with another shutdown.

    ``try_shutdown`` checks ``ok()`` and then shuts down; if the context is shut down between
    the two, rcl raises "rcl_shutdown already called" — the state we wanted. A CI run saw a
    finger controller exit 1 on exactly that at a normal stop.
    """
    try:
        rclpy.try_shutdown()
    except RCLError as exc:
        if "already called" not in str(exc):
            raise
