"""``deformable_sim``: the planar deformable object and its fingers, simulated.

It is also the finger hardware in simulation: it takes ``fingers/command`` and publishes
``fingers/state`` exactly as a real finger driver would, and re-places its fingers where
``fingers/placement`` says (the target task's planned contacts). The core
(:mod:`pliant_core.deformable`) integrates at its fixed ``dt``; this node advances it by
wall time × ``real_time_factor`` on a timer, publishes the object at ``publish_rate_hz``,
and (``publish_clock``) drives ``/clock`` so that nodes with ``use_sim_time`` follow it.
With ``lockstep_max_lag_s`` it also waits for the finger controllers (each finger is a
command source; see :mod:`pliant_core.pacing`).

Every ``checkpoint_period_s`` of wall time it keeps the simulated world (object, fingers,
their placement, sim time) in the run's ``checkpoints/``: a respawned simulator resumes it —
the object as it was, sim time on from just past the last /clock, the fingers holding until their
next command — as a real object would still be there when its driver restarts. The checkpoint
also keeps the endpoint GIDs of the commanders it had seen named: until discovery names them
again (seconds, sometimes more than 10 s under load) they are trusted by GID, not refused.

Simulator parameters: see :data:`pliant_core.deformable.config.SIM_PARAMS` (pliant_nodes' README lists
them); node parameters below.
"""

from __future__ import annotations

import math
import sys
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
from geometry_msgs.msg import Point
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Int32MultiArray
from std_srvs.srv import Trigger
from visualization_msgs.msg import Marker, MarkerArray

from pliant_core import checkpoint
from pliant_core.contract import COMMANDERS_TEXT
from pliant_core.deformable.config import SIM_PARAMS, build_simulator, replace_fingers
from pliant_core.errors import ConfigError, InputError
from pliant_core.pacing import PACING_PARAMS, LoopLatency, Pacer
from pliant_core.params import Param
from pliant_nodes import conversions as cv
from pliant_nodes.interfaces import publisher, service, subscription
from pliant_nodes.params import declare_table
from pliant_nodes.runtime import CommanderGuard, PliantNode, call_refusal, run

NODE_PARAMS: dict[str, Param] = {
    "publish_rate_hz": Param(50.0, "object and finger state publishing rate, Hz", 1.0, 1000.0),
    "marker_rate_hz": Param(10.0, "RViz/Foxglove markers rate, Hz (0 = none)", 0.0, 100.0),
    "real_time_factor": Param(1.0, "simulated seconds per wall second", 0.01, 1000.0),
    "publish_clock": Param(True, "publish /clock (sim time) and stamp messages with it"),
    "start_paused": Param(False, "hold sim time at 0 (state still published) until sim/resume: a scenario's "
                          "ready.call starts it once every node is up"),
    "frame_id": Param("world", "frame of every published position"),
    "commanders": Param("", COMMANDERS_TEXT),
    "service_clients": Param("", "nodes allowed to call sim/reset, sim/pause, sim/resume: comma-separated full "
                             "names or fnmatch patterns (\"\" = any); unseen callers refused"),
    "checkpoint_period_s": Param(0.25, "wall time between checkpoints of the simulated world in the run directory; "
                                 "a respawned simulator resumes the last one (0 = never: it starts over)",
                                 0.0, 3600.0),
    "max_steps_per_tick": Param(0, "cap on integration steps per timer tick; beyond it sim time slows down "
                                "rather than racing to catch up (0 = two nominal ticks)", 0, 10**7),
    **PACING_PARAMS,
}


class DeformableSim(PliantNode):
    executor_kind = "events"  # the closed loop's hot path, no sim-time timers (runtime.make_executor)

    def __init__(self, **node_options: Any) -> None:
        super().__init__("deformable_sim", **node_options)
        self.p = declare_table(self, NODE_PARAMS)
        self.sim_params = declare_table(self, SIM_PARAMS)
        self.sim = build_simulator(self.sim_params)  # ConfigError → clear message, exit code 2
        self.frame = self.p.frame_id
        self.state_writer: cv.FingerStateWriter | None = None  # fingers/state, serialized from a template
        self.boundary_writer: cv.PolygonWriter | None = None  # object/boundary, likewise
        self.rtf = self.p.real_time_factor
        nominal = self.rtf / self.p.publish_rate_hz / self.sim.cfg.dt
        # A stalled process must not integrate a long stretch on one stale command (it would
        # open a closed loop): past two nominal ticks, sim time slows down instead.
        max_steps = self.p.max_steps_per_tick or max(1, math.ceil(2 * nominal))
        lag = self.p.lockstep_max_lag_s
        if lag > 0 and not self.p.publish_clock:
            self.get_logger().info(f"lockstep_max_lag_s {lag:g} s ignored: without /clock the other nodes "
                                   "follow wall time, which cannot wait")
            lag = 0.0
        self.pacer = Pacer(self.sim.cfg.dt, self.rtf, max_steps, lag,
                           self.p.lockstep_release_s, wall_origin=self.wall_s())
        tick = self.rtf / self.p.publish_rate_hz
        if self.pacer.lockstep and self.pacer.max_lag_s < tick + 2 * self.sim.cfg.dt:
            self.get_logger().warning(
                f"lockstep_max_lag_s {self.pacer.max_lag_s:g} s is below one publish interval of sim time "
                f"({tick:g} s) + 2 dt: a controller answering each state one tick late will stall the sim "
                f"(lower real_time_factor or raise publish_rate_hz)")
        self.latency = LoopLatency()  # wall time from a finger state to the command answering it
        self.lag_max = 0.0  # the oldest command (sim time behind its stamp) since the last status
        self.status_t = (self.wall_s(), self.sim.t)  # achieved real-time factor since the last status
        self.paused = self.p.start_paused
        # (wall, sim) when sim time started running: the run's achieved real-time factor.
        self.run_origin: tuple[float, float] | None = None if self.paused else (self.wall_s(), self.sim.t)
        if self.paused:
            self.get_logger().info("paused at sim time 0 until sim/resume")
        self.rejected = 0
        self.accepted = 0
        self.pub_boundary = publisher(self, "object_boundary")
        self.pub_nodes = publisher(self, "object_nodes")
        self.pub_target = publisher(self, "object_target")
        self.pub_fingers = publisher(self, "finger_state")
        self.pub_markers = publisher(self, "object_markers")
        self.pub_status = publisher(self, "sim_status")
        self.pub_clock = publisher(self, "clock") if self.p.publish_clock else None
        # Raw: read by a JointStateReader (the decentralized graph sends 3,600 commands/s).
        self.reader = cv.JointStateReader()
        self.sub_cmd = subscription(self, "finger_command", self.on_command_raw, raw=True)
        self.guard = CommanderGuard(self, self.sub_cmd.topic_name, self.p.commanders, "fingers",
                                    recheck_s=0.05)
        self.holding_for_stranger = False
        self.rejected_calls = 0
        self.sub_place = subscription(self, "finger_placement", self.on_placement)
        self.srv = [service(self, "sim_reset", self.on_reset), service(self, "sim_pause", self.on_pause),
                    service(self, "sim_resume", self.on_resume)]
        self.timer = self.create_timer(1.0 / self.p.publish_rate_hz, self.tick)
        rate = self.p.marker_rate_hz
        self.marker_timer = self.create_timer(1.0 / rate, self.publish_markers) if rate > 0 else None
        # Status and metrics once per simulated second (at most 10 Hz of wall time).
        self.status_timer = self.create_timer(max(0.1, 1.0 / self.rtf), self.publish_status)
        self.spring_pairs = self.sim.mesh.springs
        m = self.sim.mesh
        self.get_logger().info(
            f"object: {m.n_points} points ({m.n_boundary} on the boundary), {m.n_springs} springs, "
            f"{self.sim.nf} fingers; dt {self.sim.cfg.dt:g} s (stable below {self.sim.dt_limit:.3g} s), "
            f"real-time factor {self.rtf:g}"
            + (f", lockstep within {self.pacer.max_lag_s:g} s of the commands" if self.pacer.lockstep else "")
        )
        self.checkpoint_period = self.p.checkpoint_period_s
        self.last_checkpoint = -math.inf
        if self.checkpoint_period > 0:
            self.resume()
        self.publish_state()

    # --------------------------------------------------------------- checkpoint
    def checkpoint_state(self) -> dict[str, Any]:
        gids = sorted(self.guard.verified | self.guard.trusted)  # rmw GIDs: 16 bytes each
        return {**checkpoint.nest("sim", self.sim.snapshot()), "wall": self.wall_s(), "paused": self.paused,
                "accepted": self.accepted, "rejected": self.rejected,
                "commander_gids": np.frombuffer(b"".join(gids), dtype=np.uint8).reshape(len(gids), -1)
                if gids else np.zeros((0, 16), np.uint8)}

    def resume(self) -> None:
        """Resume the world an earlier process of this node kept, if any."""
        state = self.load_checkpoint()
        if state is None:
            return
        try:
            snap = checkpoint.sub(state, "sim")
            nodes = [int(v) for v in np.asarray(snap["finger_nodes"]).reshape(-1)]
            sim = self.sim
            if nodes != sim.finger_nodes:
                sim = replace_fingers(sim, self.sim_params, nodes)
            paused = bool(state["paused"])
            outage = max(0.0, self.wall_s() - float(state["wall"]))
            # Sim time goes on from past the newest /clock the last process can have published
            # (one checkpoint period and two ticks after this checkpoint), not by the whole
            # outage: the world stood still meanwhile, and a 7 s restart on a loaded machine
            # had jumped every clock (and the planners' tasks) 7 s ahead.
            ahead = self.checkpoint_period + 2.0 / self.p.publish_rate_hz
            t = float(snap["t"]) + (0.0 if paused else min(outage, ahead) * self.rtf)
            sim.restore(snap, t)
            accepted, rejected = int(state["accepted"]), int(state["rejected"])
            gids = np.asarray(state.get("commander_gids", np.zeros((0, 0), np.uint8)), dtype=np.uint8)
        except (KeyError, ValueError, TypeError, ConfigError) as exc:
            self.get_logger().warning(f"starting over: checkpoint not usable ({exc})")
            return
        self.sim, self.paused, self.accepted, self.rejected = sim, paused, accepted, rejected
        # The commanders' endpoints the last process saw named: trusted while discovery has not
        # named them again for this one (their identity is the endpoint's GID, not its name).
        self.guard.trusted = {bytes(row) for row in gids}
        wall = self.wall_s()
        self.run_origin = None if paused else (wall, self.sim.t)
        self.pacer.forget()
        self.pacer.anchor(wall, self.sim.t)
        self.status_t = (wall, self.sim.t)
        self.get_logger().info(f"resumed the world from its checkpoint: sim time {self.sim.t:.3f} s (kept "
                               f"{outage:.2f} s of wall time ago), {self.sim.nf} fingers holding until their next "
                               f"command" + (", paused" if paused else ""))

    # --------------------------------------------------------------- time
    def _stamp(self) -> Any:
        if self.pub_clock is not None:
            return cv.stamp_from_seconds(self.sim.t)
        return self.get_clock().now().to_msg()

    def wall_s(self) -> float:
        return float(self.get_clock().now().nanoseconds) * 1e-9  # this node is the clock: never sim time

    def tick(self) -> None:
        if not self.paused:
            wall = self.wall_s()
            n = self.pacer.steps(wall, self.sim.t)
            if n:
                self.sim.step(n)
            elif self.pacer.held and wall - self.last_publish < 0.5:
                # Waiting for the controllers: the same state again would only wake every
                # subscriber (and take the CPU they need); a heartbeat twice a second.
                return
            if self.pacer.take_released():
                self.get_logger().warning(f"lockstep: a finger's commands stopped for "
                                          f"{self.pacer.release_s:g} s; no longer waiting for it")
        self.publish_state()
        if self.checkpoint_period > 0 and self.last_publish - self.last_checkpoint >= self.checkpoint_period:
            self.last_checkpoint = self.last_publish
            self.save_checkpoint(self.checkpoint_state())

    # --------------------------------------------------------------- publishing
    def publish_state(self) -> None:
        self.last_publish = self.wall_s()
        stamp = self._stamp()
        h = cv.header(stamp, self.frame)
        # Topics nobody subscribes to (object/nodes without a recorder, say) are not built:
        # a PoseArray of every point each tick was a tenth of this node's time.
        if self.pub_boundary.get_subscription_count():
            boundary = self.sim.boundary()
            if self.boundary_writer is None or self.boundary_writer.n_points != len(boundary):
                self.boundary_writer = cv.PolygonWriter(len(boundary), self.frame)
            self.pub_boundary.publish(self.boundary_writer.serialize(stamp, boundary))
        if self.pub_nodes.get_subscription_count():
            self.pub_nodes.publish(cv.pose_array(self.sim.positions(), h))
        # The closed loops' inputs last but one (the target point the pushing fingers answer,
        # the finger states the shape controllers answer), the /clock of the step last: a
        # controller takes its input before its clock message (it handled that first when the
        # clock led), and this node has nothing left to do while the controllers answer.
        if self.sim.target_tri >= 0 and self.pub_target.get_subscription_count():
            self.pub_target.publish(cv.point_stamped(self.sim.target_position(), h))
        if self.sim.nf:
            if self.state_writer is None or self.state_writer.n_values != 2 * self.sim.nf:
                self.state_writer = cv.FingerStateWriter(range(self.sim.nf), self.frame)  # (fingers placed anew)
            self.pub_fingers.publish(self.state_writer.serialize(
                stamp, self.sim.finger_positions(), self.sim.finger_velocities(), self.sim.contact_forces()))
            self.latency.sent(cv.seconds_from_stamp(stamp), self.wall_s())
        if self.pub_clock is not None:
            self.pub_clock.publish(Clock(clock=stamp))

    def publish_markers(self) -> None:
        if not self.pub_markers.get_subscription_count():
            return
        h = cv.header(self._stamp(), self.frame)
        pts = self.sim.positions()

        def marker(mid: int, kind: int, scale: float, rgba: tuple[float, float, float, float]) -> Marker:
            m = Marker(header=h, ns="deformable_sim", id=mid, type=kind, action=Marker.ADD)
            m.pose.orientation.w = 1.0
            m.scale.x = m.scale.y = m.scale.z = scale
            m.color.r, m.color.g, m.color.b, m.color.a = rgba
            return m

        outline = marker(0, Marker.LINE_STRIP, 0.001, (0.1, 0.4, 0.9, 1.0))
        b = self.sim.boundary()
        outline.points = [Point(x=float(x), y=float(y)) for x, y in np.vstack([b, b[:1]])]
        springs = marker(1, Marker.LINE_LIST, 0.0003, (0.6, 0.6, 0.6, 0.6))
        springs.points = [Point(x=float(x), y=float(y)) for x, y in pts[self.spring_pairs.reshape(-1)]]
        out = [outline, springs]
        if self.sim.nf:
            fingers = marker(2, Marker.SPHERE_LIST, 0.004, (0.9, 0.3, 0.1, 1.0))
            fingers.points = [Point(x=float(x), y=float(y)) for x, y in self.sim.finger_positions()]
            out.append(fingers)
        if self.sim.target_tri >= 0:
            target = marker(3, Marker.SPHERE, 0.004, (0.1, 0.8, 0.2, 1.0))
            tp = self.sim.target_position()
            target.pose.position = Point(x=float(tp[0]), y=float(tp[1]))
            out.append(target)
        self.pub_markers.publish(MarkerArray(markers=out))

    def _achieved_rtf(self) -> float:
        """Sim seconds per wall second since sim time first ran (NaN before)."""
        if self.run_origin is None:
            return math.nan
        wall = self.wall_s() - self.run_origin[0]
        return (self.sim.t - self.run_origin[1]) / wall if wall > 0 else math.nan

    def publish_status(self) -> None:
        e = self.sim.energies()
        wall = self.wall_s()
        achieved = (self.sim.t - self.status_t[1]) / max(wall - self.status_t[0], 1e-9)
        self.status_t = (wall, self.sim.t)
        values = {"sim_time_s": self.sim.t, "real_time_factor": achieved, "elastic_energy_j": e["elastic_j"],
                  "kinetic_energy_j": e["kinetic_j"], "commands_accepted": self.accepted,
                  "commands_rejected": self.rejected, "lockstep_waited_s": self.pacer.waited_s,
                  "command_lag_max_s": self.lag_max}
        window = self.latency.take()
        values.update({"loop_latency_p50_s": window["p50_s"], "loop_latency_p99_s": window["p99_s"],
                       "loop_latency_max_s": window["max_s"]})
        self.lag_max = 0.0
        self.pub_status.publish(DiagnosticStatus(
            level=DiagnosticStatus.OK, name=self.get_fully_qualified_name(),
            message="paused" if self.paused else "running",
            values=[KeyValue(key=k, value=repr(float(v))) for k, v in values.items()]))
        metrics = {"sim_time_s": self.sim.t, "sim_commands_rejected": self.rejected,
                   "sim_commands_refused_foreign": self.guard.refused,
                   "sim_elastic_energy_j": e["elastic_j"], "sim_real_time_factor": self._achieved_rtf()}
        run = self.latency.percentiles(self.latency.total)
        if run["n"]:
            metrics.update({"loop_latency_p50_s": run["p50_s"], "loop_latency_p99_s": run["p99_s"],
                            "loop_latency_max_s": run["max_s"]})
        self.publish_metrics(metrics)

    # --------------------------------------------------------------- commands and services
    def on_command_raw(self, raw: bytes) -> None:
        try:
            msg = self.reader.read(raw)
        except Exception as exc:  # the type support's own error on bytes that are no JointState
            self.rejected += 1
            self.get_logger().warning(f"rejected finger command: undecodable ({exc})", throttle_duration_sec=1.0)
            return
        self.on_command(msg)

    def on_command(self, msg: JointState | cv.RawJointState) -> None:
        if self.guard.refuses():
            if not self.holding_for_stranger:  # hold still: the fingers stay where they are now
                self.sim.hold(range(self.sim.nf))
                self.holding_for_stranger = True
            return
        self.holding_for_stranger = False
        try:
            ids, values, mode = cv.parse_finger_joints(msg, self.sim.nf)
            if mode == "position":
                self.sim.set_position_targets(ids, values)
            else:
                self.sim.set_forces(ids, values)
            self.accepted += 1
            if self.accepted == 1:
                self.get_logger().info(f"first finger command accepted at sim time {self.sim.t:.3f} s")
            stamp, wall = cv.seconds_from_stamp(msg.header.stamp), self.wall_s()
            self.lag_max = max(self.lag_max, self.sim.t - stamp)
            self.latency.answered(stamp, wall)
            self.pacer.heard_many(ids, stamp, wall)
        except InputError as exc:
            # Rejected whole: the fingers keep their last safe command.
            self.rejected += 1
            self.get_logger().warning(f"rejected finger command: {exc}", throttle_duration_sec=1.0)

    def on_placement(self, msg: Int32MultiArray) -> None:
        nodes = [int(v) for v in msg.data]
        if nodes and nodes == self.sim.finger_nodes:
            # The same plan again (a respawned planner republishes it): the fingers stay where they
            # are — placing them anew would move them back to their nodes mid-task.
            self.get_logger().info(f"fingers already placed at boundary points {nodes}: kept where they are")
            return
        try:
            self.sim = replace_fingers(self.sim, self.sim_params, nodes)
        except ConfigError as exc:
            self.rejected += 1
            self.get_logger().warning(f"rejected finger placement {nodes}: {exc}")
            return
        self.pacer.forget()
        self.get_logger().info(f"fingers placed at boundary points {nodes} ({self.sim_params.finger_mode}), "
                               f"holding, at sim time {self.sim.t:.3f} s")
        self.publish_state()

    def refused_call(self, service_id: str, res: Trigger.Response) -> bool:
        name = self.srv[("sim_reset", "sim_pause", "sim_resume").index(service_id)].service_name
        why = call_refusal(self, name, self.p.service_clients)
        if why is None:
            return False
        self.rejected_calls += 1
        res.success = False
        res.message = f"refused: {why}; nothing changed"
        self.get_logger().error(res.message)
        return True

    def on_reset(self, _req: Trigger.Request, res: Trigger.Response) -> Trigger.Response:
        if self.refused_call("sim_reset", res):
            return res
        self.sim.reset()
        self.pacer.forget()
        self.pacer.anchor(self.wall_s(), self.sim.t)
        self.publish_state()
        res.success, res.message = True, "object and fingers reset to rest, sim time 0"
        return res

    def on_pause(self, _req: Trigger.Request, res: Trigger.Response) -> Trigger.Response:
        if self.refused_call("sim_pause", res):
            return res
        self.paused = True
        res.success, res.message = True, f"paused at sim time {self.sim.t:.3f} s"
        return res

    def on_resume(self, _req: Trigger.Request, res: Trigger.Response) -> Trigger.Response:
        if self.refused_call("sim_resume", res):
            return res
        if self.paused:
            self.paused = False
            self.pacer.anchor(self.wall_s(), self.sim.t)
            if self.run_origin is None:
                self.run_origin = (self.wall_s(), self.sim.t)
        res.success, res.message = True, f"running from sim time {self.sim.t:.3f} s"
        return res


def main(args: list[str] | None = None) -> int:
    return run(DeformableSim, args)


if __name__ == "__main__":
    sys.exit(main())
