"""``finger_controller``: position PI / PD / robust control of a group of fingers (SPEC §2).

Drives the fingers listed in ``fingers`` (all by default) toward ``shape/desired_contacts``
from their own ``fingers/state``: one process for all fingers, or one process per finger
(each in its own namespace, topics remapped to the shared ones) — the law is per finger and
no finger uses another's data. Publishes ``fingers/command`` (forces, or position targets
in ``position`` mode) on a timer at ``control_rate_hz`` of node-clock time, with the
measured dt. Stale or missing inputs → no command (the finger driver then holds).
"""

from __future__ import annotations

import sys

import numpy as np
from geometry_msgs.msg import PoseArray
from sensor_msgs.msg import JointState

from pliant_core.deformable.config import SIM_PARAMS
from pliant_core.errors import InputError
from pliant_core.shape.task import CONTROLLER_PARAMS, make_controller, object_model
from pliant_nodes import conversions as cv
from pliant_nodes.interfaces import publisher, subscription
from pliant_nodes.params import declare_table
from pliant_nodes.runtime import PliantNode, run


class FingerControllerNode(PliantNode):
    def __init__(self) -> None:
        super().__init__("finger_controller")
        p = declare_table(self, CONTROLLER_PARAMS)
        sim_params = declare_table(self, SIM_PARAMS)
        self.ctrl, self.ids, self.p = make_controller(p, sim_params)
        self.ids_arr = np.asarray(self.ids)
        self.model = object_model(sim_params, self.p["model_stiffness_scale"]) if self.p["feedforward"] else None
        self.state: tuple[np.ndarray, np.ndarray] | None = None
        self.desired: np.ndarray | None = None
        self.last_t: float | None = None
        self.pub = publisher(self, "finger_command")
        self.sub_s = subscription(self, "finger_state", self.on_state)
        self.sub_d = subscription(self, "shape_desired_contacts", self.on_desired)
        self.timer = self.create_timer(1.0 / float(self.p["control_rate_hz"]), self.tick)
        self.get_logger().info(f"{self.ctrl.mode} control of fingers {self.ids[0]}..{self.ids[-1]} "
                               f"({len(self.ids)} fingers) at {self.p['control_rate_hz']:g} Hz")

    def on_state(self, msg: JointState) -> None:
        try:
            pos, vel, _ = cv.parse_finger_state(msg, self.ids)
        except InputError as exc:
            self.get_logger().warning(f"ignored finger state: {exc}", throttle_duration_sec=2.0)
            return
        self.state = (pos, vel)

    def on_desired(self, msg: PoseArray) -> None:
        pts = cv.points_from_pose_array(msg)
        if len(pts) <= int(self.ids_arr.max()) or not np.all(np.isfinite(pts)):
            self.get_logger().warning("desired contacts malformed (too few or NaN): ignored",
                                      throttle_duration_sec=2.0)
            return
        self.desired = pts

    def tick(self) -> None:
        t = self.get_clock().now().nanoseconds * 1e-9
        if self.state is None or self.desired is None:
            self.last_t = t
            return
        dt = t - self.last_t if self.last_t is not None else 1.0 / float(self.p["control_rate_hz"])
        self.last_t = t
        if dt <= 0:
            return  # sim time did not advance (paused): send nothing new
        p, v = self.state
        ff = self.model.contact_forces(self.desired)[self.ids_arr] if self.model is not None else None
        try:
            u = self.ctrl.update(p, v, self.desired[self.ids_arr], dt, ff)
        except InputError as exc:
            self.get_logger().warning(f"no command: {exc}", throttle_duration_sec=2.0)
            return
        mode = "position" if self.ctrl.mode == "position" else "force"
        self.pub.publish(cv.finger_command(cv.header(self.get_clock().now().to_msg(), "world"), self.ids, u,
                                           mode=mode))


def main(args: list[str] | None = None) -> int:
    return run(FingerControllerNode, args)


if __name__ == "__main__":
    sys.exit(main())
