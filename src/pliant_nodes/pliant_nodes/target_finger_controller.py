"""``target_finger_controller``: one pushing finger of the target-point task.

Finger ``finger`` of the plan on ``target/contacts``. From ``object/target`` (its stamp gives
the measured dt) and ``target/desired`` it runs the target PI law on each new target
measurement (at most ``control_rate_hz`` of data time; one older than ``input_timeout_s`` by
the node clock when it arrives is not answered), takes its own push-only share and passes it
through its passivity port (observer only under ``target_control: pi``); publishes the force
command for its finger on ``fingers/command`` and ``target/port`` (observer energy, α, force).
One process per finger, each in its own namespace; the node is named ``finger_controller``
like the shape task's, so the simulator's commanders patterns hold for both.

The one thing the three share is the PI integral: each publishes it on ``target/law`` and
hears the other two's (in ``finger_namespace``). It integrates only while both are heard
within ``peer_timeout_s`` of measurement time (one whose controller is down is held:
integrating would wind up against it), pulls its integral to the three's mean, and a
controller resumed from its checkpoint takes the others' integral before it integrates
(:class:`pliant_core.target_point.task.TargetFinger`).

It answers measurements instead of running a node-clock timer: a simulator in lockstep holds
its clock until the loop has answered its newest state, and a clock-driven timer does not fire
while the clock stands still.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Callable
from typing import Any

import numpy as np
from geometry_msgs.msg import PointStamped, PoseArray, Vector3, Vector3Stamped

from pliant_core import checkpoint
from pliant_core.errors import ConfigError, InputError
from pliant_core.pacing import AnswerGate
from pliant_core.params import Param
from pliant_core.target_point.task import CONTROL_PARAMS, LIVE_GAINS, TargetFinger
from pliant_nodes import conversions as cv
from pliant_nodes.interfaces import publisher, subscription
from pliant_nodes.params import declare_table
from pliant_nodes.runtime import PliantNode, run

NODE_PARAMS: dict[str, Param] = {
    "input_timeout_s": Param(0.25, "a target measurement older than this when it arrives (node clock) is not "
                             "answered, s", 1e-3, 100.0),
}

REFERENCE_SPEED_SANITY = 1.0  # m/s: no target reference of this project moves this fast
# The law's state is written every this many commands (0.2 s at 100 Hz, ~1 ms a write).
CHECKPOINT_EVERY = 20


class TargetFingerController(PliantNode):
    executor_kind = "events"  # the closed loop's hot path, no sim-time timers (runtime.make_executor)

    def __init__(self, **node_options: Any) -> None:
        super().__init__("finger_controller", **node_options)
        self.node_p = declare_table(self, NODE_PARAMS)
        self.pub = publisher(self, "finger_command")
        self.init_target()

    def init_target(self) -> None:
        self.tp = declare_table(self, CONTROL_PARAMS, live={k: self.target_gain_setter(k) for k in LIVE_GAINS})
        self.k = self.tp.finger
        self.finger: TargetFinger | None = None
        self.u: np.ndarray | None = None
        self.x: tuple[float, np.ndarray] | None = None  # (stamp s, position m)
        self.ref: tuple[float, np.ndarray, np.ndarray] | None = None  # (stamp, x_d, v_d)
        self.pub_port = publisher(self, "target_port")
        self.pub_law = publisher(self, "target_law")
        pattern = self.tp.finger_namespace
        if "{k}" not in pattern:
            raise ConfigError(f"finger_namespace must contain {{k}} (finger 0, 1, 2), got {pattern!r}")
        self.sub_laws = [subscription(self, "target_law", self.law_callback(j), namespace=pattern.format(k=j))
                         for j in range(3) if j != self.k]
        self.joined_logged = False
        self.sub_c = subscription(self, "target_contacts", self.on_contacts)
        # Newest sample only: behind a stall the law answers the target as it is now, not a
        # queue of old positions (each old one made a command the simulator applied late).
        self.sub_x = subscription(self, "object_target", self.on_target, latest_only=True)
        self.sub_r = subscription(self, "target_desired", self.on_reference, latest_only=True)
        self.gate = AnswerGate(1.0 / self.tp.control_rate_hz)
        self.answers = 0  # commands sent; the law's state is kept every CHECKPOINT_EVERY of them
        self.writer = cv.FingerCommandWriter([self.k], "force", "world")
        self.get_logger().info(f"target task: finger {self.k}, {self.tp.target_control} control at "
                               f"{self.tp.control_rate_hz:g} Hz; waiting for the contact plan")

    def target_gain_setter(self, name: str) -> Callable[[Any], None]:
        def apply(value: Any) -> None:
            if self.finger is not None:
                self.finger.set_gains(**{LIVE_GAINS[name]: value})
            self.tp = self.tp.with_values({name: value})  # and for a law started later
        return apply

    def on_contacts(self, msg: PoseArray) -> None:
        try:
            _, u = cv.parse_contacts(msg)
            if len(u) != 3:
                raise InputError(f"the plan has {len(u)} contacts, the target task 3")
            if self.ref is not None and self.finger is not None and not np.allclose(u, self.finger.u, atol=1e-9):
                # The task runs on one plan; another one while pushing turned the push directions
                # under a running integrator (peak force 1.84 N against 1.28 N).
                raise InputError("a different plan arrived while the task runs: the task keeps its plan")
            finger = TargetFinger(self.k, u, self.tp)
        except InputError as exc:
            self.get_logger().warning(f"ignored contact plan: {exc}", throttle_duration_sec=2.0)
            return
        if self.finger is not None and np.allclose(u, self.finger.u, atol=1e-9):
            return  # the same plan again (a respawned planner): keep the running law
        self.finger, self.u = finger, finger.u[self.k]
        self.get_logger().info(f"plan received: push direction ({self.u[0]:.3f}, {self.u[1]:.3f})")
        self.resume_law()

    def resume_law(self) -> None:
        """A respawned controller carries on the law an earlier process of it kept for this plan:
        the other two fingers still hold their integrals, and the three agree on the desired
        force only while those agree (see TargetFinger.state)."""
        state = self.load_checkpoint()
        if state is None or self.finger is None:
            return
        try:
            self.finger.restore(checkpoint.sub(state, "law"))
        except (KeyError, ValueError, TypeError, ConfigError) as exc:
            self.get_logger().warning(f"law starts fresh: checkpoint not usable ({exc})")
            return
        integral = self.finger.law.integral * self.finger.law.g.ki
        self.get_logger().info(f"resumed the law from its checkpoint: integral term ({integral[0]:.3f}, "
                               f"{integral[1]:.3f}) N, observer energy {self.finger.port.energy:.3g} J")

    def law_callback(self, j: int) -> Callable[[Vector3Stamped], None]:
        def on_law(msg: Vector3Stamped) -> None:
            if self.finger is None or self.stamp_refused(msg.header.stamp, f"finger {j}'s law"):
                return
            try:
                self.finger.hear(j, cv.seconds_from_stamp(msg.header.stamp),
                                 np.array([msg.vector.x, msg.vector.y]), msg.vector.z > 0.5)
            except InputError as exc:
                self.get_logger().warning(f"ignored finger {j}'s law: {exc}", throttle_duration_sec=2.0)
        return on_law

    def on_target(self, msg: PointStamped) -> None:
        checked = self.checked_point(msg, "object_target", "target")  # a far-future stamp: a PI step of 1e6 s
        if checked is None:
            return
        if self.x is not None and checked[0] < self.x[0]:
            self.get_logger().warning(f"ignored target stamped {checked[0]:.3f} s: older than {self.x[0]:.3f} s",
                                      throttle_duration_sec=2.0)
            return
        self.x = checked
        self.control_target()

    def on_reference(self, msg: PointStamped) -> None:
        checked = self.checked_point(msg, "target_desired", "reference")
        if checked is None:
            return
        t, x_d = checked
        v_d = np.zeros(2)
        if self.ref is not None:
            if t <= self.ref[0]:
                self.get_logger().warning(f"ignored reference stamped {t:.3f} s: not newer than {self.ref[0]:.3f} s",
                                          throttle_duration_sec=2.0)
                return
            v_d = (x_d - self.ref[1]) / (t - self.ref[0])
            speed = float(np.linalg.norm(v_d))
            if speed > REFERENCE_SPEED_SANITY:
                self.get_logger().warning(f"ignored reference: it moves at {speed:.4g} m/s, beyond "
                                          f"{REFERENCE_SPEED_SANITY:g} m/s", throttle_duration_sec=2.0)
                return
        self.ref = (t, x_d, v_d)

    def control_target(self) -> None:
        if self.finger is None or self.u is None or self.x is None:
            return
        if self.ref is None:
            # Armed: the plan and a measurement are here, no reference yet. Say so on the port
            # (no force); the planner starts the reference once all three fingers have — one
            # finger that matched the plan 2.2 s late had let the other two shove the target
            # 82 mm off before it joined.
            self.pub_port.publish(Vector3Stamped(header=cv.header(cv.stamp_from_seconds(self.x[0]), ""),
                                                 vector=Vector3(x=self.finger.port.energy, y=self.finger.port.alpha,
                                                                z=0.0)))
            return
        t_x, x = self.x
        now = self.get_clock().now()
        if now.nanoseconds * 1e-9 - t_x > self.node_p.input_timeout_s:
            self.get_logger().warning("target measurement is stale: no command", throttle_duration_sec=2.0)
            return
        if self.gate.answer(t_x) is None:
            return
        gaps = self.finger.gaps
        try:
            f = self.finger.update(t_x, x, self.ref[1], self.ref[2])
        except InputError as exc:
            self.get_logger().warning(f"no command: {exc}", throttle_duration_sec=2.0)
            return
        if self.finger.gaps != gaps:
            self.get_logger().warning("target measurements resumed after a gap: not integrated across it")
        if self.finger.held_s > self.finger.peer_timeout_s:
            ages = ", ".join(f"finger {j}'s " + ("never heard" if math.isinf(a) else f"{a:.2f} s old")
                             for j, a in sorted(self.finger.silent_peers(t_x).items()))
            self.get_logger().warning(f"integral held {self.finger.held_s:.2f} s: law of {ages} (peer_timeout_s "
                                      f"{self.finger.peer_timeout_s:g} s)", throttle_duration_sec=2.0)
        if self.finger.joined is not None and not self.joined_logged:
            integral = self.finger.law.integral * self.finger.law.g.ki
            self.get_logger().info(f"joined the other fingers' law ({self.finger.joined}): integral term "
                                   f"({integral[0]:.3f}, {integral[1]:.3f}) N")
            self.joined_logged = True
        stamp = cv.stamp_from_seconds(t_x)  # the measurement it answers
        self.pub.publish(self.writer.serialize(stamp, (f * self.u)[None, :]))
        if self.finger.law_due(t_x):
            integral, agrees = self.finger.shared()
            self.pub_law.publish(Vector3Stamped(header=cv.header(stamp, ""), vector=Vector3(
                x=float(integral[0]), y=float(integral[1]), z=1.0 if agrees else 0.0)))
        self.answers += 1
        if self.answers % CHECKPOINT_EVERY == 0:
            self.save_checkpoint(checkpoint.nest("law", self.finger.state()))
        port = self.finger.port
        self.pub_port.publish(Vector3Stamped(header=cv.header(stamp, ""), vector=Vector3(x=port.energy, y=port.alpha,
                                                                                         z=f)))


def main(args: list[str] | None = None) -> int:
    return run(TargetFingerController, args)


if __name__ == "__main__":
    sys.exit(main())
