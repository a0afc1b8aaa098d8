"""Diagnostic probe node: a heartbeat, optional metrics, completion and exit on cue.

Used by ``scripts/pliant doctor`` (two processes talking) and by the graph tests of the
orchestrator (readiness, respawn, required-node exit, shutdown escalation).

Parameters (all optional):
- ``rate_hz`` (float, 0.1–1000, default 10): heartbeat rate.
- ``complete_after_s`` (float, ≥ 0, default 0 = never): report the task complete after this
  many seconds of node-clock time, publishing ``probe_beats`` as a run metric.
- ``exit_after_s`` (float, ≥ 0, default 0 = never) and ``exit_code`` (int, default 0): end
  the process on its own.
- ``ignore_signals`` (bool, default false): ignore SIGINT and SIGTERM, to test escalation.
"""

from __future__ import annotations

import signal
import sys
from typing import Any

import rclpy
from rcl_interfaces.msg import FloatingPointRange, ParameterDescriptor
from rclpy.signals import SignalHandlerOptions
from std_msgs.msg import Header

from pliant_nodes.interfaces import publisher
from pliant_nodes.runtime import PliantNode, run


def _float_param(lo: float, hi: float, text: str) -> ParameterDescriptor:
    return ParameterDescriptor(
        description=text,
        floating_point_range=[FloatingPointRange(from_value=lo, to_value=hi, step=0.0)],
    )


class Probe(PliantNode):
    def __init__(self, **node_options: Any) -> None:
        super().__init__("pliant_probe", **node_options)
        rate = self.declare_parameter("rate_hz", 10.0, _float_param(0.1, 1000.0, "heartbeat rate, Hz")).value
        self.complete_after = self.declare_parameter(
            "complete_after_s", 0.0, _float_param(0.0, 1e6, "report completion after, s (0 = never)")
        ).value
        self.exit_after = self.declare_parameter(
            "exit_after_s", 0.0, _float_param(0.0, 1e6, "exit on its own after, s (0 = never)")
        ).value
        self.exit_with = self.declare_parameter("exit_code", 0).value
        self.declare_parameter("ignore_signals", False)
        self.beats = 0
        self.completed = False
        self.start = self.get_clock().now()
        self.pub = publisher(self, "probe_heartbeat")
        self.timer = self.create_timer(1.0 / rate, self.tick)
        self.get_logger().info(f"probe up, heartbeat at {rate:g} Hz")

    def tick(self) -> None:
        now = self.get_clock().now()
        self.beats += 1
        self.pub.publish(Header(stamp=now.to_msg(), frame_id=str(self.beats)))
        elapsed = (now - self.start).nanoseconds * 1e-9
        if self.complete_after > 0 and elapsed >= self.complete_after and not self.completed:
            self.completed = True
            self.publish_metrics({"probe_beats": self.beats, "probe_elapsed_s": elapsed})
            self.report_status(True, f"complete after {self.beats} beats")
        if self.exit_after > 0 and elapsed >= self.exit_after:
            self.get_logger().info(f"exiting on cue with code {self.exit_with}")
            self.request_exit(int(self.exit_with))


def main(args: list[str] | None = None) -> int:
    argv = args if args is not None else sys.argv
    if "ignore_signals:=true" in " ".join(argv).replace(" ", ""):
        # Test hook for the orchestrator's SIGTERM → SIGKILL escalation.
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
        node = Probe()
        while True:
            rclpy.spin_once(node, timeout_sec=0.1)
    return run(Probe, argv)


if __name__ == "__main__":
    sys.exit(main())
