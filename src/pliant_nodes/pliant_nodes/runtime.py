"""Common node life cycle: init, spin until shutdown or a requested exit, clean teardown.

Jazzy idioms: ``rclpy.init`` installs SIGINT/SIGTERM handlers that shut the context down;
spinning then raises ``ExternalShutdownException`` (or ``KeyboardInterrupt``), both of which
end the node quietly with exit code 0 — no traceback on Ctrl-C.
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from typing import TypeVar

import rclpy
from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
from rclpy._rclpy_pybind11 import RCLError
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException, ParameterException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node

from pliant_nodes.interfaces import publisher

N = TypeVar("N", bound="PliantNode")


class PliantNode(Node):
    """A Node that can ask to end the process and report run metrics and completion."""

    def __init__(self, name: str, **kwargs: object) -> None:
        super().__init__(name, **kwargs)  # type: ignore[arg-type]
        self.exit_code: int | None = None
        self._metrics_pub = publisher(self, "run_metrics")
        self._status_pub = publisher(self, "run_status")

    def request_exit(self, code: int = 0) -> None:
        """End spinning after the current callback; ``main`` returns ``code``."""
        self.exit_code = code

    def publish_metrics(self, metrics: dict[str, float]) -> None:
        """Publish a flat name → number map (SI units in the names) for summary.json."""
        msg = DiagnosticStatus(level=DiagnosticStatus.OK, name=self.get_fully_qualified_name())
        msg.values = [KeyValue(key=k, value=repr(float(v))) for k, v in metrics.items()]
        self._metrics_pub.publish(msg)

    def report_status(self, ok: bool, message: str) -> None:
        """Signal that this node's task is complete (ok) or failed; a scenario may end on it."""
        level = DiagnosticStatus.OK if ok else DiagnosticStatus.ERROR
        self._status_pub.publish(
            DiagnosticStatus(level=level, name=self.get_fully_qualified_name(), message=message)
        )


def run(factory: Callable[[], N], args: list[str] | None = None) -> int:
    """Create the node with ``factory`` and spin it; returns the process exit code."""
    try:
        rclpy.init(args=args if args is not None else sys.argv)
    except Exception as exc:  # malformed --ros-args: rcl's own message, no traceback
        print(f"[FATAL] cannot start: {exc}", file=sys.stderr, flush=True)
        return 2
    node: N | None = None
    code = 0
    try:
        try:
            node = factory()
        except (ValueError, ParameterException, InvalidParameterValueException,
                InvalidParameterTypeException) as exc:
            # Bad configuration (ConfigError, out-of-range parameter): a clear message, no traceback.
            print(f"[FATAL] cannot start: {exc}", file=sys.stderr, flush=True)
            return 2
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        failures = 0
        while rclpy.ok() and node.exit_code is None:
            try:
                executor.spin_once(timeout_sec=0.1)
                failures = 0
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
                node.get_logger().warning(f"spin failed ({exc}); continuing", throttle_duration_sec=5.0)
        if node.exit_code is not None:
            code = node.exit_code
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            try:
                node.destroy_node()
            except Exception as exc:  # a race with the signal handler's shutdown: not worth a traceback
                print(f"[WARN] {node.get_name()}: teardown after shutdown: {exc}", file=sys.stderr, flush=True)
        rclpy.try_shutdown()
    return code
