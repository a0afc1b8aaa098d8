"""``magnetic_tracker``: tracker driver node; the device is a backend found by name
(``backend``) among the entry points of group ``pliant.drivers.tracker`` (see
:mod:`pliant_drivers`) — ``sim`` and ``ndi`` ship with Pliant, a lab's own driver installs
beside them.

Samples at ``rate_hz`` and publishes, per sample, ``tracker/status`` (visible, quality,
frame number, why not visible) and, when the tool is visible, ``tracker/pose`` stamped with
the capture time. A backend that raises is logged, its sample is published as a status
(not visible, reason ``driver_error``, level ERROR, the error in the message) and the node
keeps sampling.

- ``sim``: samples ``needle/tip_truth`` with Gaussian noise (``sigma``), bursts of drop-outs
  and a measurement volume (seeded), and publishes each sample ``latency_s`` after its
  capture (a queue drained by a timer).
- ``ndi``: an NDI Aurora / Polaris / Vega through scikit-surgerynditracker (``tracker_type``,
  ``serial_port`` or ``ip_address``, ``romfiles``, ``tool_index``); ``tracker_type: dummy``
  runs without hardware (every tool reported not visible).
"""

from __future__ import annotations

import sys
from collections import deque
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseStamped

from pliant_core.errors import InputError
from pliant_core.needle.devices import TrackerSample, new_sample_instant
from pliant_core.needle.task import TRACKER_PARAMS
from pliant_drivers.interfaces import TrackerBackend
from pliant_nodes import conversions as cv
from pliant_nodes.interfaces import publisher, subscription
from pliant_nodes.params import declare_table, load_device
from pliant_nodes.runtime import PliantNode, run


class MagneticTracker(PliantNode):
    executor_kind = "events"  # its sim-time periodic work runs from /clock (PliantNode.create_periodic)

    def __init__(self, **node_options: Any) -> None:
        super().__init__("magnetic_tracker", **node_options)
        self.p = declare_table(self, TRACKER_PARAMS)
        self.backend = self.p.backend
        self.device: TrackerBackend = load_device(self, "tracker", self.backend, self.p)
        self.truth: Any = None
        self.last_sample_t: float | None = None
        self.queue: deque[tuple[int, Any, TrackerSample, str]] = deque()  # (due ns, stamp, sample, error)
        self.samples = self.lost = 0  # samples taken, and those not visible: tracker_lost_fraction
        self.latency = self.p.latency_s if self.device.needs_truth else 0.0
        self.latency_ns = round(self.latency * 1e9)
        self.pub_pose = publisher(self, "tracker_pose")
        self.pub_status = publisher(self, "tracker_status")
        if self.device.needs_truth:
            # The tracker samples the truth as it is now: no history (a respawned tracker would
            # first sample the actuator's last 10 s of it).
            self.sub = subscription(self, "needle_tip_truth", self.on_truth, volatile=True)
        self.timer = self.create_periodic(1.0 / self.p.rate_hz, self.tick)
        self.release = self.create_periodic(0.002, self.publish_due) if self.latency > 0 else None
        self.get_logger().info(f"magnetic tracker ({self.backend}) at {self.p.rate_hz:g} Hz")

    def on_truth(self, msg: PoseStamped) -> None:
        # A truth stamped far ahead once became last_sample_t: no sample was taken again until
        # the clock got there (the EKF then starved, the needle stopped, the run timed out).
        if self.stamp_refused(msg.header.stamp, "ground truth") or \
                self.frame_refused(msg.header, "needle_tip_truth", "ground truth"):
            return
        if self.truth is not None and cv.seconds_from_stamp(msg.header.stamp) < cv.seconds_from_stamp(self.truth[0]):
            self.get_logger().warning("ignored ground truth: older than the newest one", throttle_duration_sec=2.0)
            return
        try:
            self.truth = (msg.header.stamp, cv.matrix_from_pose(msg.pose))
        except InputError as exc:
            self.get_logger().warning(f"ignored ground truth: {exc}", throttle_duration_sec=2.0)

    def tick(self) -> None:
        now = self.get_clock().now()
        if self.device.needs_truth:
            if self.truth is None:
                return
            stamp, g = self.truth
            t = cv.seconds_from_stamp(stamp)
            if not new_sample_instant(self.last_sample_t, t, self.p.rate_hz):
                return
            self.last_sample_t = t
        else:
            stamp, g = now.to_msg(), None
        error = ""
        try:
            sample = self.device.sample(g)
        except Exception as exc:  # a driver error must not end the node: report it, try again
            self.get_logger().error(f"tracker backend {self.backend!r} failed: {exc}", throttle_duration_sec=2.0)
            nan = float("nan")
            sample = TrackerSample(np.full(3, nan), np.full((3, 3), nan), False, nan, 0, "driver_error")
            error = f"not visible: driver error: {exc}"
        self.samples += 1
        self.lost += 0 if sample.visible else 1
        if self.samples % max(1, round(self.p.rate_hz)) == 0:  # about once a second
            self.publish_metrics({"tracker_lost_fraction": self.lost / self.samples})
        self.queue.append((now.nanoseconds + self.latency_ns, stamp, sample, error))
        if self.release is None:
            self.publish_due()

    def publish_due(self) -> None:
        # Due times in integer ns: a pose due on a clock step goes out on it (in float seconds
        # the sum could round past the step and wait for the next).
        now_ns = self.get_clock().now().nanoseconds
        while self.queue and self.queue[0][0] <= now_ns:
            _, stamp, s, error = self.queue.popleft()
            values = {"visible": "1" if s.visible else "0", "quality_m": repr(s.quality),
                      "frame_number": str(s.frame), "reason": s.reason,
                      "stamp": repr(cv.seconds_from_stamp(stamp))}
            level = DiagnosticStatus.OK if s.visible else DiagnosticStatus.ERROR if error else DiagnosticStatus.WARN
            self.pub_status.publish(DiagnosticStatus(
                level=level, name=self.get_fully_qualified_name(),
                message="visible" if s.visible else error or f"not visible: {s.reason}",
                values=[KeyValue(key=k, value=v) for k, v in values.items()]))
            if s.visible:
                g = np.eye(4)
                g[:3, :3], g[:3, 3] = s.rotation, s.position
                self.pub_pose.publish(cv.pose_stamped(g, cv.header(stamp, "world")))

    def destroy_node(self) -> None:
        self.device.close()
        super().destroy_node()


def main(args: list[str] | None = None) -> int:
    return run(MagneticTracker, args)


if __name__ == "__main__":
    sys.exit(main())
