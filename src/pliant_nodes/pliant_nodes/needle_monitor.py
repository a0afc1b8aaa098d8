"""``needle_monitor`` (simulation only): the ground-truth judge of a needle run.

Compares ``needle/tip_truth`` with ``needle/estimate`` / ``needle/ekf_state`` (position and
orientation errors, NEES) and with ``needle/target``; keeps the tracker's measurements for
the figures. When ``needle_controller`` reports completion it publishes the run metrics
(tip_error_m, ekf_position_rmse_m, ekf_orientation_rmse_rad, insertion_length_m, nees_mean),
writes ``needle_trace.npz`` into the run directory and reports completion itself.

Each estimate is judged against the truth at its own stamp: it waits until the truth up to
that stamp has arrived (the topics come from different processes, and under a backlog the
estimate can overtake the truth it is about), and is not judged where no two truth samples
at most ``truth_gap_s`` apart surround its stamp (``ekf_estimates_unjudged`` counts those: a
gap in the truth is not an EKF error). The truth topic keeps its last 10 s for late
subscribers (transient local): a loaded run's monitor once matched the actuator 2.6 s after the
needle began to move, and 178 estimates went unjudged. For the same reason the final tip error waits,
after the controller's completion, until this node's own joint states show the stage at rest
and its truth has come up to that time and to the newest estimate (at most ``settle_timeout_s``
of wall time; then it judges with what it has and says so): with 100 Hz truth and joint states
queued behind, a loaded run once judged a truth 0.6 s old — 2.96 mm "from the target" for a
tip that had come to rest 0.35 mm from it.
"""

from __future__ import annotations

import math
import os
import sys
from collections import deque
from pathlib import Path
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import PointStamped, PoseStamped, PoseWithCovarianceStamped
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from pliant_core.errors import InputError
from pliant_core.needle.ekf import nees
from pliant_core.needle.task import NeedleTrace, TruthHistory, orientation_error
from pliant_core.params import Param
from pliant_nodes import conversions as cv
from pliant_nodes.interfaces import subscription
from pliant_nodes.params import declare_table
from pliant_nodes.runtime import PliantNode, run

NODE_PARAMS: dict[str, Param] = {
    "controller": Param("needle_controller", "name of the controller whose completion ends the run"),
    "settle_timeout_s": Param(5.0, "after the completion, the longest wait (wall time) for the truth to catch up "
                              "with the stage at rest, s", 0.0, 600.0),
    "truth_gap_s": Param(0.05, "an estimate is judged only where truth samples at most this far apart surround "
                         "its stamp, s", 1e-4, 10.0),
}


class NeedleMonitor(PliantNode):
    executor_kind = "events"  # six streams at up to 100 Hz: the SingleThreadedExecutor took 35-39 % of a core

    def __init__(self, **node_options: Any) -> None:
        super().__init__("needle_monitor", **node_options)
        self.p = declare_table(self, NODE_PARAMS)
        self.truth = TruthHistory(self.p.truth_gap_s)
        self.unjudged = 0  # estimates with no truth around their stamp (a gap in the truth)
        self.target: np.ndarray | None = None
        self.insertion = 0.0
        self.trace: NeedleTrace | None = None
        self.pos_err: list[float] = []
        self.ang_err: list[float] = []
        self.nees: list[float] = []
        # (t, estimated pose, (pose, covariance) from the EKF state)
        self.waiting: deque[tuple[float, np.ndarray | None, tuple[np.ndarray, np.ndarray] | None]] = deque()
        self.done = False
        self.completion: DiagnosticStatus | None = None  # the controller's, while the truth catches up
        self.completion_wall = 0.0
        self.newest_estimate = -math.inf
        self.joint_t = -math.inf  # stamp of the newest joint state
        self.at_rest_since: float | None = None  # joint-state stamp from which the stage is at rest
        self.settle_timer = self.create_timer(0.1, self.try_finish, clock=self.steady)
        self.subs = [subscription(self, "needle_tip_truth", self.on_truth),
                     subscription(self, "needle_estimate", self.on_estimate),
                     subscription(self, "needle_ekf_state", self.on_state),
                     subscription(self, "tracker_pose", self.on_measurement),
                     subscription(self, "needle_target", self.on_target),
                     subscription(self, "needle_joint_states", self.on_joints),
                     subscription(self, "run_status", self.on_status)]

    def refused(self, msg: Any, topic_id: str, what: str, newest: float, reorder_s: float = 1e-9) -> bool:
        """A message the judge must not use: another frame, a stamp that is no time or far
        ahead, or one more than ``reorder_s`` older than the newest of its kind."""
        if self.frame_refused(msg.header, topic_id, what) or self.stamp_refused(msg.header.stamp, what):
            return True
        if cv.seconds_from_stamp(msg.header.stamp) < newest - reorder_s:
            self.get_logger().warning(f"ignored {what}: older than the newest one", throttle_duration_sec=2.0)
            return True
        return False

    def on_truth(self, msg: PoseStamped) -> None:
        if self.refused(msg, "needle_tip_truth", "true tip pose", self.truth.newest):
            return
        try:
            self.truth.append(cv.seconds_from_stamp(msg.header.stamp), cv.matrix_from_pose(msg.pose))
        except InputError:
            return
        self.judge()
        self.try_finish()

    def judge(self, everything: bool = False) -> None:
        """Compare the waiting estimates with the truth at their stamps, once it is here."""
        newest = self.truth.newest
        while self.waiting and (everything or self.waiting[0][0] <= newest + 1e-9):
            t, g, state = self.waiting.popleft()
            g_true = self.truth.at(t, final=everything)
            if g_true is None:
                self.unjudged += 1
                continue
            if g is not None and self.trace is not None:
                self.pos_err.append(float(np.linalg.norm(g[:3, 3] - g_true[:3, 3])))
                self.ang_err.append(orientation_error(g_true[:3, :3], g[:3, :3]))
                self.trace.t.append(t)
                self.trace.true.append(g_true[:3, 3].copy())
                self.trace.estimate.append(g[:3, 3].copy())
                self.trace.depth.append(self.insertion)
            if state is not None:
                try:
                    self.nees.append(nees(g_true, *state))
                except np.linalg.LinAlgError:
                    pass

    def on_target(self, msg: PointStamped) -> None:
        p = np.array([msg.point.x, msg.point.y, msg.point.z])
        if np.all(np.isfinite(p)):
            self.target = p
            if self.trace is None:
                self.trace = NeedleTrace(label="needle", target=p)

    def on_joints(self, msg: JointState) -> None:
        if self.stamp_refused(msg.header.stamp, "joint state"):
            return
        t = cv.seconds_from_stamp(msg.header.stamp)
        if t <= self.joint_t:
            return
        try:
            v, w, pos = cv.parse_needle_state(msg)
        except InputError:
            return
        if pos is not None:
            self.insertion = pos[0]
        self.joint_t = t
        if abs(v) < 1e-9 and abs(w) < 1e-9:
            if self.at_rest_since is None:
                self.at_rest_since = t
        else:
            self.at_rest_since = None
        self.try_finish()

    def on_measurement(self, msg: PoseStamped) -> None:
        if self.trace is None or self.done:
            return
        p = np.array([msg.pose.position.x, msg.pose.position.y, msg.pose.position.z])
        if np.all(np.isfinite(p)) and not self.frame_refused(msg.header, "tracker_pose", "tracker pose"):
            self.trace.measured.append(p)

    def on_estimate(self, msg: PoseWithCovarianceStamped) -> None:
        # (an EKF's measurement update may follow its later-stamped drop-out prediction)
        if self.trace is None or self.done or self.refused(msg, "needle_estimate", "estimate", self.newest_estimate,
                                                           reorder_s=1.0):
            return
        try:
            g = cv.matrix_from_pose(msg.pose.pose)
        except InputError:
            return
        t = cv.seconds_from_stamp(msg.header.stamp)
        self.newest_estimate = max(self.newest_estimate, t)
        self.waiting.append((t, g, None))
        self.judge()

    def on_state(self, msg: Float64MultiArray) -> None:
        if self.done or len(msg.data) != 44:  # [stamp s, position (3), quaternion x y z w (4), P (36)]
            return
        if not np.all(np.isfinite(msg.data)) or abs(float(msg.data[0]) - self.newest_estimate) > 1.0:
            return  # not a state of an estimate this node has seen
        data = np.asarray(msg.data, dtype=float)
        try:
            g_est = cv.pose_from_values(data[1:8])
        except InputError:
            return  # not a pose (e.g. a quaternion that is not unit length)
        self.waiting.append((float(data[0]), None, (g_est, data[8:].reshape(6, 6))))
        self.judge()

    def on_status(self, msg: DiagnosticStatus) -> None:
        if self.done or self.completion is not None or not msg.name.endswith(f"/{self.p.controller}"):
            return
        if not self.own_run(msg):
            self.get_logger().warning(f"ignored a completion from run {msg.hardware_id!r} (this run is "
                                      f"{self.run_id!r}): another graph on this domain", throttle_duration_sec=5.0)
            return
        self.completion = msg
        self.completion_wall = self.steady_s()
        self.try_finish()

    def caught_up(self) -> bool:
        """This node's data describe the end: the stage at rest and the truth up to then."""
        if self.at_rest_since is None or not self.truth:
            return False
        return self.truth.newest >= max(self.at_rest_since, self.newest_estimate) - 1e-9

    def try_finish(self) -> None:
        if self.done or self.completion is None:
            return
        waited = self.steady_s() - self.completion_wall
        if not self.caught_up():
            if waited < self.p.settle_timeout_s:
                return
            newest = self.truth.newest
            self.get_logger().warning(f"the truth did not catch up with the stage at rest within {waited:.1f} s "
                                      f"(newest truth {newest:.3f} s, joint states {self.joint_t:.3f} s): judged "
                                      "with what is here")
        self.finish(self.completion)

    def finish(self, msg: DiagnosticStatus) -> None:
        self.judge(everything=True)
        self.done = True
        g = self.truth.last
        tip = float(np.linalg.norm(g[:3, 3] - self.target)) if g is not None and self.target is not None else math.nan
        rms = lambda v: float(np.sqrt(np.mean(np.square(v)))) if v else math.nan
        metrics = {"tip_error_m": tip, "ekf_position_rmse_m": rms(self.pos_err),
                   "ekf_orientation_rmse_rad": rms(self.ang_err), "insertion_length_m": self.insertion,
                   "nees_mean": float(np.mean(self.nees)) if self.nees else math.nan,
                   "ekf_estimates_unjudged": float(self.unjudged)}
        if self.unjudged:
            self.get_logger().warning(f"{self.unjudged} estimate(s) not judged: no truth samples within "
                                      f"{self.p.truth_gap_s:g} s around their stamps")
        self.publish_metrics({k: v for k, v in metrics.items() if math.isfinite(v)})
        run_dir = os.environ.get("PLIANT_RUN_DIR")
        if run_dir and self.trace is not None:
            if self.target is not None:
                self.trace.target = self.target
            self.trace.save(Path(run_dir) / "needle_trace.npz")
        ok = msg.level == DiagnosticStatus.OK
        self.get_logger().info(f"run over ({msg.message}): tip error {tip * 1e3:.3f} mm, EKF position RMSE "
                               f"{metrics['ekf_position_rmse_m'] * 1e3:.3f} mm, NEES {metrics['nees_mean']:.2f}")
        # The controller's message is what its estimate said; in simulation the truth goes first.
        self.report_status(ok, f"tip_error_m={tip:.3e}: true tip {tip * 1e3:.3f} mm from the target "
                               f"(controller: {msg.message})")


def main(args: list[str] | None = None) -> int:
    return run(NeedleMonitor, args)


if __name__ == "__main__":
    sys.exit(main())
