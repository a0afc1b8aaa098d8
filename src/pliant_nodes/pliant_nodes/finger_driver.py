"""``finger_driver``: real (or simulated free) fingers behind a backend, with the finger
interface of ``deformable_sim``: ``fingers/command`` in, ``fingers/state`` out.

The device is a backend found by name (``backend``) among the entry points of group
``pliant.drivers.finger`` (shipped: ``sim``, free point-mass fingers). Every command is
checked here, whatever the backend — finite, known fingers, one of position / effort,
forces within ``finger_force_limit``, targets within ``finger_reach`` of the start — and a
bad one is refused whole (the fingers keep their last safe command); without a command for
``command_timeout_s`` the fingers hold; a backend error holds them and is logged.
"""

from __future__ import annotations

import sys
from typing import Any

import numpy as np
from sensor_msgs.msg import JointState

from pliant_core.contract import COMMANDERS_TEXT
from pliant_core.errors import InputError
from pliant_core.params import Param
from pliant_drivers.interfaces import FingerBackend, FingerReading
from pliant_nodes import conversions as cv
from pliant_nodes.interfaces import publisher, subscription
from pliant_nodes.params import declare_table, load_device
from pliant_nodes.runtime import CommanderGuard, PliantNode, run

DRIVER_PARAMS: dict[str, Param] = {
    "backend": Param("sim", "device backend by entry-point name (group pliant.drivers.finger)"),
    "n_fingers": Param(3, "number of fingers", 1, 1000),
    "rate_hz": Param(100.0, "device loop and fingers/state rate, Hz", 1.0, 10000.0),
    "command_timeout_s": Param(0.5, "hold the fingers when no command came for this long, s", 1e-3, 3600.0),
    "finger_force_limit": Param(10.0, "largest force command, N", 1e-6, 1e5),
    "finger_reach": Param(0.1, "farthest position target from a finger's start, m", 1e-6, 100.0),
    "frame_id": Param("world", "frame of the published positions"),
    "commanders": Param("", COMMANDERS_TEXT),
}


class FingerDriver(PliantNode):
    def __init__(self, **node_options: Any) -> None:
        super().__init__("finger_driver", **node_options)
        self.p = declare_table(self, DRIVER_PARAMS)
        self.device: FingerBackend = load_device(self, "finger", self.p.backend, self.p)
        self.n = int(self.device.n_fingers)
        self.dt = 1.0 / self.p.rate_hz
        self.device.enable()
        self.reading: FingerReading = self.device.step(0.0)
        self.start = self.reading.positions.copy()
        self.last_cmd: float | None = None
        self.holding = True
        self.rejected = 0
        self.pub = publisher(self, "finger_state")
        self.sub = subscription(self, "finger_command", self.on_command)
        self.guard = CommanderGuard(self, self.sub.topic_name, self.p.commanders, "fingers")
        self.timer = self.create_timer(self.dt, self.tick)
        self.get_logger().info(f"finger driver ({self.p.backend}): {self.n} fingers, holding until commanded")

    def now_s(self) -> float:
        return float(self.get_clock().now().nanoseconds) * 1e-9

    def on_command(self, msg: JointState) -> None:
        if self.guard.refuses():
            if not self.holding:
                self.device.hold()
                self.holding = True
            return
        try:
            ids, values, mode = cv.parse_finger_joints(msg, self.n)
            if mode == "position":
                far = np.linalg.norm(values - self.start[ids], axis=1)
                if np.any(far > self.p.finger_reach):
                    raise InputError(f"a target is {far.max():.4g} m from its start; reach is "
                                     f"{self.p.finger_reach} m")
            else:
                mag = np.linalg.norm(values, axis=1)
                if np.any(mag > self.p.finger_force_limit):
                    raise InputError(f"a force is {mag.max():.4g} N; limit {self.p.finger_force_limit} N")
            self.device.command(list(ids), values, mode)
        except InputError as exc:
            self.rejected += 1
            self.get_logger().warning(f"rejected finger command: {exc}", throttle_duration_sec=1.0)
            return
        self.last_cmd = self.now_s()
        self.holding = False

    def tick(self) -> None:
        now = self.now_s()
        if not self.holding and (self.last_cmd is None or now - self.last_cmd > self.p.command_timeout_s):
            self.device.hold()
            self.holding = True
        try:
            self.reading = self.device.step(self.dt)
        except Exception as exc:  # a device error: hold, report, keep running
            self.device.hold()
            self.holding = True
            self.get_logger().error(f"finger device failed, fingers held: {exc}", throttle_duration_sec=2.0)
            return
        r = self.reading
        self.pub.publish(cv.finger_state(cv.header(self.get_clock().now().to_msg(), self.p.frame_id),
                                         r.positions, r.velocities, r.forces))

    def destroy_node(self) -> None:
        self.device.hold()
        self.device.close()
        super().destroy_node()


def main(args: list[str] | None = None) -> int:
    return run(FingerDriver, args)


if __name__ == "__main__":
    sys.exit(main())
