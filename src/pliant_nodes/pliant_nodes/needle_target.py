"""``needle_target``: publishes the needle's target on ``needle/target`` (latched), fixed or
drifting at ``drift`` m/s to stand for tissue deformation (or an imaging system's output)."""

from __future__ import annotations

import sys
from typing import Any

import numpy as np

from pliant_core.errors import ConfigError
from pliant_core.needle.task import TARGET_PARAMS
from pliant_nodes import conversions as cv
from pliant_nodes.interfaces import publisher
from pliant_nodes.params import declare_table
from pliant_nodes.runtime import PliantNode, run


class NeedleTarget(PliantNode):
    executor_kind = "events"  # its sim-time periodic work runs from /clock (PliantNode.create_periodic)

    def __init__(self, **node_options: Any) -> None:
        super().__init__("needle_target", **node_options)
        self.p = declare_table(self, TARGET_PARAMS)
        self.target = np.asarray(self.p.target, dtype=float)
        self.drift = np.asarray(self.p.drift, dtype=float)
        if self.target.shape != (3,) or self.drift.shape != (3,):
            raise ConfigError(f"target and drift must be [x, y, z], got {self.p.target} and {self.p.drift}")
        self.t0: float | None = None
        self.pub = publisher(self, "needle_target")
        self.timer = self.create_periodic(1.0 / self.p.publish_rate_hz, self.tick)
        self.get_logger().info(f"target at {np.round(self.target * 1e3, 2).tolist()} mm, drift "
                               f"{np.round(self.drift * 1e3, 3).tolist()} mm/s")

    def tick(self) -> None:
        now = self.get_clock().now()
        t = now.nanoseconds * 1e-9
        if self.t0 is None:
            self.t0 = t
        p = self.target + self.drift * (t - self.t0)
        msg = cv.point_stamped(p[:2], cv.header(now.to_msg(), "world"))
        msg.point.z = float(p[2])
        self.pub.publish(msg)


def main(args: list[str] | None = None) -> int:
    return run(NeedleTarget, args)


if __name__ == "__main__":
    sys.exit(main())
