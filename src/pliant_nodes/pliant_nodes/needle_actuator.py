"""``needle_actuator``: the 2-axis needle actuation unit (insertion stage, rotation motor).

Velocity commands on ``needle/command`` (joints insertion m/s, rotation rad/s); every limit is
enforced here by :class:`pliant_core.needle.devices.Actuator` whatever the backend: speed
(clamped up to 10x the limit, counted; beyond it refused, the axes stop), acceleration, travel
(stops there), command timeout (decelerates to rest), NaN or infinite (refused, stops).
Services ``needle/estop`` (latches) and ``needle/reset_estop``.
Publishes ``needle/joint_states`` at ``rate_hz`` and ``needle/actuator_status``.

The device is a backend found by name (``backend``) among the entry points of group
``pliant.drivers.needle_actuator``; a backend that raises stops the axes (e-stop latched).
Backend ``sim``: integrates the needle in tissue (bevel-tip kinematics with
``true_curvature``, which the controller does not know), publishes the true tip pose on
``needle/tip_truth`` (sim only) and, with ``publish_clock``, ``/clock``; with
``lockstep_max_lag_s`` it waits for the controller's commands (:mod:`pliant_core.pacing`).
"""

from __future__ import annotations

import math
import sys
from typing import Any

from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

from pliant_core.errors import ConfigError, InputError
from pliant_core.needle.task import ACTUATOR_PARAMS, make_actuator
from pliant_core.pacing import PACING_PARAMS, Pacer
from pliant_drivers.interfaces import ActuatorReading, NeedleActuatorBackend
from pliant_nodes import conversions as cv
from pliant_nodes.interfaces import publisher, service, subscription
from pliant_nodes.params import declare_table, load_device
from pliant_nodes.runtime import CommanderGuard, PliantNode, run


class NeedleActuator(PliantNode):
    executor_kind = "events"  # the needle loop's stage: its timers run on wall time (it is the clock)

    def __init__(self, **node_options: Any) -> None:
        super().__init__("needle_actuator", **node_options)
        self.p = declare_table(self, {**ACTUATOR_PARAMS, **PACING_PARAMS})
        self.act = make_actuator(self.p)  # ConfigError → exit 2 with the reason
        self.device: NeedleActuatorBackend = load_device(self, "needle_actuator", self.p.backend, self.p)
        self.kappa = self.p.true_curvature
        self.reading = ActuatorReading(0.0, 0.0, 0.0, 0.0)
        self.fault: str | None = None
        self.dt = 1.0 / self.p.rate_hz
        self.rtf = self.p.real_time_factor
        self.sim_t = 0.0
        self.publish_every = max(1, round(self.p.rate_hz / self.p.publish_rate_hz))
        lag = self.p.lockstep_max_lag_s
        if lag > 0 and (self.p.backend != "sim" or not self.p.publish_clock):
            # The same parameter files serve a real device: it cannot wait for its controller.
            self.get_logger().info(f"lockstep_max_lag_s {lag:g} s ignored: backend {self.p.backend!r}"
                                   f"{'' if self.p.publish_clock else ' without /clock'} runs in real time")
            lag = 0.0
        # A stalled process slows sim time rather than jumping on a stale command.
        self.pacer = Pacer(self.dt, self.rtf, 2 * self.publish_every, lag, self.p.lockstep_release_s,
                           wall_origin=self.wall_s())
        self.pub_joints = publisher(self, "needle_joint_states")
        self.pub_status = publisher(self, "needle_actuator_status")
        self.pub_truth = publisher(self, "needle_tip_truth")
        self.pub_clock = publisher(self, "clock") if self.p.publish_clock else None
        self.sub = subscription(self, "needle_command", self.on_command)
        self.guard = CommanderGuard(self, self.sub.topic_name, self.p.commanders, "axes")
        self.srv = [service(self, "needle_estop", self.on_estop), service(self, "needle_reset_estop", self.on_reset)]
        self.timer = self.create_timer(self.publish_every * self.dt / self.rtf, self.tick)
        self.status_timer = self.create_timer(0.5, self.publish_status)
        try:
            self.device.enable()  # only now, after configuration; at rest until commanded
        except Exception as exc:
            raise ConfigError(f"the {self.p.backend} actuator cannot be enabled: {exc}") from None
        self.get_logger().info(f"needle actuator ({self.p.backend}): travel {self.act.lim.travel * 1e3:.0f} mm, "
                               f"≤ {self.act.lim.max_speed * 1e3:.1f} mm/s, ≤ {self.act.lim.max_rotation_speed:.2f} "
                               f"rad/s; true curvature {self.kappa:g} 1/m; at rest until commanded")

    def now_s(self) -> float:
        if self.pub_clock is not None:
            return self.sim_t
        return float(self.get_clock().now().nanoseconds) * 1e-9

    def check_commanders(self) -> None:
        """A stranger on needle/command stops the axes at once (not only at its first message)."""
        was = bool(self.guard.foreign)
        if self.guard.check() and not was:
            self.act.set_command(0.0, 0.0, self.now_s())

    def on_command(self, msg: JointState) -> None:
        self.check_commanders()
        if self.guard.refuses():
            return
        try:
            u1, u2 = cv.parse_needle_velocity(msg)
            self.act.set_command(u1, u2, self.now_s())
            self.pacer.heard("controller", cv.seconds_from_stamp(msg.header.stamp), self.wall_s())
        except InputError as exc:
            self.get_logger().warning(f"refused needle command: {exc}", throttle_duration_sec=1.0)

    def on_estop(self, _req: Trigger.Request, res: Trigger.Response) -> Trigger.Response:
        self.act.estop()
        self.device.stop()
        self.get_logger().warning("E-STOP: both axes stopped; commands refused until needle/reset_estop")
        res.success, res.message = True, "e-stopped (latched)"
        return res

    def on_reset(self, _req: Trigger.Request, res: Trigger.Response) -> Trigger.Response:
        if self.fault is not None:
            try:
                self.device.enable()
            except Exception as exc:
                res.success, res.message = False, f"device still failing: {exc}"
                return res
            self.fault = None
        self.act.reset_estop()
        res.success, res.message = True, "e-stop cleared; at rest until the next command"
        return res

    def fail(self, why: str) -> None:
        """A device error: stop, latch the e-stop, stop talking to the device until reset."""
        self.fault = why
        self.act.estop()
        self.device.stop()
        self.get_logger().error(f"actuator device failed, axes stopped, e-stop latched: {why}")

    def wall_s(self) -> float:
        return float(self.get_clock().now().nanoseconds) * 1e-9  # this node is the clock: never sim time

    def tick(self) -> None:
        due = self.pacer.steps(self.wall_s(), self.sim_t)
        if self.pacer.take_released():
            self.get_logger().warning(f"lockstep: no command for {self.pacer.release_s:g} s; no longer waiting "
                                      f"for the controller")
        if due <= 0:
            return
        for _ in range(due):
            t = self.now_s()
            v, w = self.act.step(self.dt, t)  # every limit enforced here, whatever the backend
            if self.fault is None:
                try:
                    self.reading = self.device.drive(v, w, self.dt)
                except Exception as exc:  # a driver error stops the axes and is reported
                    self.fail(str(exc))
            self.sim_t += self.dt
        stamp = cv.stamp_from_seconds(self.sim_t) if self.pub_clock is not None else self.get_clock().now().to_msg()
        h = cv.header(stamp, "world")
        r = self.reading
        self.pub_joints.publish(cv.needle_joints(h, [r.insertion_speed, r.rotation_speed], [r.insertion, r.rotation]))
        g = self.device.tip_pose()
        if g is not None:  # simulation only: the ground truth
            self.pub_truth.publish(cv.pose_stamped(g, h))
        # /clock last: a node whose sim-time timer fires on it (the tracker sampling the
        # truth) then finds the state of that instant already there, not the one before.
        if self.pub_clock is not None:
            self.pub_clock.publish(Clock(clock=stamp))

    def publish_status(self) -> None:
        self.publishers_seen = -1  # a full look twice a second (a publisher may replace another)
        self.check_commanders()
        a = self.act
        level = DiagnosticStatus.ERROR if a.estopped or self.guard.foreign else DiagnosticStatus.OK
        message = f"device fault: {self.fault}" if self.fault is not None else a.status
        if self.guard.foreign:
            message = f"foreign publisher(s) on needle/command: {', '.join(self.guard.foreign)}; axes held still"
        values: dict[str, Any] = {"insertion_m": a.position, "rotation_rad": a.angle, "clamped": a.clamped,
                                  "rejected": a.rejected, "estopped": int(a.estopped)}
        self.pub_status.publish(DiagnosticStatus(level=level, name=self.get_fully_qualified_name(), message=message,
                                                 values=[KeyValue(key=k, value=repr(float(v)))
                                                         for k, v in values.items()]))
        if math.isfinite(a.position):
            self.publish_metrics({"insertion_length_m": a.position, "actuator_commands_clamped": a.clamped,
                                  "actuator_commands_refused": a.rejected,
                                  "actuator_commands_refused_foreign": self.guard.refused})

    def destroy_node(self) -> None:
        # Safe by default: zero speed on shutdown.
        self.act.estop()
        self.device.stop()
        self.device.close()
        super().destroy_node()


def main(args: list[str] | None = None) -> int:
    return run(NeedleActuator, args)


if __name__ == "__main__":
    sys.exit(main())
