"""``finger_controller``: position PI / PD / robust control of a group of fingers (shape task).

Drives the fingers listed in ``fingers`` (all by default) toward ``shape/desired_contacts`` from
their own ``fingers/state``: one node for all fingers, or one node per finger (each in its own
namespace, topics remapped to the shared ones; a process each, or several composed into one
container process) — the law is per finger and no finger uses another's data. The state is
read raw (:class:`pliant_nodes.conversions.JointStateReader`, newest sample only) and the
command published raw (:class:`~pliant_nodes.conversions.FingerCommandWriter`): 36 such nodes
read 3,600 states and send 3,600 commands per second. Publishes ``fingers/command`` (forces, or
position targets in ``position`` mode) in answer to ``fingers/state``: at most one update per
1 / ``control_rate_hz`` of the states' own time on average, every state when they come at that
rate or slower, with dt the time between the states answered
(:class:`pliant_core.pacing.AnswerGate`). No state or no desired contacts → no command (the
finger driver then holds). Every command is stamped with the capture time of the measurement
it answers (the simulator's lockstep measures the loop's latency by it).

It answers measurements instead of running a node-clock timer: a simulator in lockstep holds
its clock until the loop has answered its newest state, and a clock-driven timer does not fire
while the clock stands still. The target-point task's pushing finger is the
``target_finger_controller`` executable.
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from typing import Any

import numpy as np
from sensor_msgs.msg import JointState

from pliant_core.deformable.config import SIM_PARAMS
from pliant_core.errors import InputError
from pliant_core.pacing import AnswerGate
from pliant_core.shape.task import CONTROLLER_PARAMS, LIVE_GAINS, contact_guard, make_controller, object_model
from pliant_nodes import conversions as cv
from pliant_nodes.interfaces import publisher, subscription
from pliant_nodes.params import declare_table
from pliant_nodes.runtime import PliantNode, run


class FingerControllerNode(PliantNode):
    executor_kind = "events"  # the closed loop's hot path, no sim-time timers (runtime.make_executor)

    def __init__(self, **node_options: Any) -> None:
        super().__init__("finger_controller", **node_options)
        self.pub = publisher(self, "finger_command")
        p = declare_table(self, CONTROLLER_PARAMS, live={k: self.shape_gain_setter(k) for k in LIVE_GAINS})
        sim_params = declare_table(self, SIM_PARAMS)
        self.ctrl, self.ids, self.p = make_controller(p, sim_params)
        self.ids_arr = np.asarray(self.ids)
        self.model = object_model(sim_params, self.p.model_stiffness_scale) if self.p.feedforward else None
        self.guard = contact_guard(sim_params)
        self.desired: np.ndarray | None = None
        self.gate = AnswerGate(1.0 / self.p.control_rate_hz)
        self.writer = cv.FingerCommandWriter(self.ids, "position" if self.ctrl.mode == "position" else "force", "world")
        self.reader = cv.JointStateReader()  # raw: 36 nodes each read every 72-joint state
        self.sub_s = subscription(self, "finger_state", self.on_state_raw, raw=True, latest_only=True)
        self.contacts_reader = cv.PosePointsReader()  # raw: 36 nodes each read the 36 desired contacts
        self.sub_d = subscription(self, "shape_desired_contacts", self.on_desired_raw, raw=True)
        self.get_logger().info(f"{self.ctrl.mode} control of fingers {self.ids[0]}..{self.ids[-1]} "
                               f"({len(self.ids)} fingers) at {self.p.control_rate_hz:g} Hz")

    def shape_gain_setter(self, name: str) -> Callable[[Any], None]:
        def apply(value: Any) -> None:
            self.ctrl.set_gains(**{name: value})
            self.p = self.p.with_values({name: value})
        return apply

    def on_state_raw(self, raw: bytes) -> None:
        msg = self.decoded(raw, self.reader.read, "finger state")
        if msg is not None:
            self.on_state(msg)

    def on_state(self, msg: JointState | cv.RawJointState) -> None:
        try:
            pos, vel = cv.parse_finger_motion(msg, self.ids)
        except InputError as exc:
            self.get_logger().warning(f"ignored finger state: {exc}", throttle_duration_sec=2.0)
            return
        if self.desired is None:
            self.get_logger().info("finger states arrive; no desired contacts yet (shape/desired_contacts): "
                                   "no command", throttle_duration_sec=2.0)
            return
        gaps = self.gate.gaps
        dt = self.gate.answer(cv.seconds_from_stamp(msg.header.stamp))
        if dt is None:
            return  # within a control period of the last answer, or the same state again (paused)
        if self.gate.gaps != gaps:
            self.get_logger().warning(f"finger states resumed after a gap of {self.gate.last_gap_s:.3f} s: "
                                      "not integrated across it")
        try:
            u = self.ctrl.update(pos, vel, self.desired_own, dt, self.ff)
        except InputError as exc:
            self.get_logger().warning(f"no command: {exc}", throttle_duration_sec=2.0)
            return
        self.pub.publish(self.writer.serialize(msg.header.stamp, u))  # stamped with the state it answers

    def on_desired_raw(self, raw: bytes) -> None:
        try:
            _, pts = self.contacts_reader.read(raw)
        except Exception as exc:  # the type support's own error on bytes that are no PoseArray
            self.get_logger().warning(f"ignored desired contacts: undecodable ({exc})", throttle_duration_sec=2.0)
            return
        self.on_desired(pts)

    def on_desired(self, points: np.ndarray) -> None:
        try:
            pts = self.guard.check(points)
        except InputError as exc:
            self.get_logger().warning(f"ignored: {exc}", throttle_duration_sec=2.0)
            return
        if self.desired is None:  # what a respawned controller waits on: say when it has it
            self.get_logger().info(f"desired contacts received ({len(pts)} points): controlling")
        self.desired = pts
        self.desired_own = pts[self.ids_arr]
        # Feed-forward: the model's forces at the desired contacts (they change at the plan's rate).
        self.ff = self.model.contact_forces(pts)[self.ids_arr] if self.model is not None else None


def main(args: list[str] | None = None) -> int:
    return run(FingerControllerNode, args)


if __name__ == "__main__":
    sys.exit(main())
