"""The needle EKF's input sequencing.

Which data the filter takes, in which order, and what it publishes when. The ``needle_ekf``
node runs it on what DDS delivers; its unit tests run it on made-up timelines,
deterministically.

:class:`EkfSequencer` takes joint states and tracker positions with their stamps (and the
caller's clocks: ``now``, a clock that may be sim time; ``wall``, a steady clock, s) and keeps:

- **the input history**: with joint positions, the mean speed over each interval between two
  joint states (the encoders' exact increments), else the reported speeds from each stamp on;
- **the waiting measurements**: a measurement waits until the joint states up to its capture
  time have arrived, or until the joint states have been silent for ``input_wait_s`` of wall
  time (then the last known speeds are used, and counted in ``late``). So the result does not
  depend on which topic arrived first. Neither the clock nor later tracker stamps are evidence
  that inputs are missing: under a backlog both run ahead of queued joint states;
- **the mode**: ``waiting`` (no data), ``acquiring`` (the filter is not confirmed: nothing is
  published), ``tracking``, ``predicting`` (a drop-out: the joint states run 1.5 tracker
  periods past the last accepted measurement, and a prediction to their time is published;
  the filter itself is not moved past data that may still arrive) and ``stale`` (no accepted
  measurement for ``stale_timeout_s``: nothing is published, so the controller stops).

Each call may leave estimates to publish and notes to log; :meth:`take` hands them over.
"""

from __future__ import annotations

import copy
import math
from bisect import bisect_right, insort
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from pliant_core.errors import InputError
from pliant_core.needle.ekf import NeedleEKF, reacquire_hint

FloatArray = NDArray[np.float64]
MAX_INPUTS = 4000  # input history kept (about 20 s at 200 Hz); the oldest 1000 go when it is full


@dataclass(frozen=True)
class Estimate:
    """An estimate to publish: the pose ``g`` (4×4) and error covariance ``P`` (6×6) at ``t``.

    ``predicted`` during a drop-out.
    """

    t: float
    g: FloatArray
    P: FloatArray
    predicted: bool = False


@dataclass(frozen=True)
class Note:
    """Something to log.

    ``level`` info | warning | error; ``kind`` names the event (a caller throttles each kind
    on its own); ``throttle``: may repeat, log it throttled.
    """

    level: str
    kind: str
    text: str
    throttle: bool = True


class EkfSequencer:
    """Feeds a :class:`NeedleEKF` its joint states and tracker poses in time order (module text)."""

    def __init__(self, ekf: NeedleEKF, entry: FloatArray, *, tracker_rate_hz: float, input_wait_s: float,
                 stale_timeout_s: float, speed_sanity: tuple[float, float] = (math.inf, math.inf)) -> None:
        self.ekf = ekf
        self.entry = np.asarray(entry, dtype=float)
        self.tracker_period_s = 1.0 / float(tracker_rate_hz)
        self.input_wait_s = float(input_wait_s)
        self.stale_timeout_s = float(stale_timeout_s)
        self.speed_sanity = speed_sanity  # largest insertion (m/s) and rotation (rad/s) speeds believed
        self.rotation: float | None = None  # the stage's rotation (rad) in the newest joint state
        self.t_filter: float | None = None
        self.t_meas: float | None = None  # the last accepted measurement
        self.inputs_t: list[float] = []
        self.inputs_u: list[tuple[float, float]] = []
        self.last_joint: tuple[float, tuple[float, float] | None] | None = None  # (stamp, positions)
        self.pending: list[tuple[float, FloatArray]] = []  # measurements waiting for their inputs, by stamp
        self.late = 0  # measurements filtered without the joint states up to their capture time
        self.joint_wall: float | None = None  # wall time of the last joint state: is that stream alive?
        self.mode = "waiting"
        self._estimates: list[Estimate] = []
        self._notes: list[Note] = []

    def take(self) -> tuple[list[Estimate], list[Note]]:
        """The estimates to publish and the notes to log since the last call."""
        out = (self._estimates, self._notes)
        self._estimates, self._notes = [], []
        return out

    def _note(self, level: str, kind: str, text: str, throttle: bool = True) -> None:
        self._notes.append(Note(level, kind, text, throttle))

    # ------------------------------------------------------------------ inputs
    def on_joints(self, t: float, u: tuple[float, float], positions: tuple[float, float] | None,
                  wall: float) -> None:
        """A joint state stamped ``t``.

        ``u``: the reported speeds (m/s, rad/s); ``positions``: the joint positions (m, rad),
        when given.
        """
        if self.last_joint is not None and t <= self.last_joint[0]:
            if t < self.last_joint[0]:
                self._note("warning", "joint_order",
                           f"ignored joint state stamped {t:.3f} s: older than {self.last_joint[0]:.3f} s")
            return
        last = self.last_joint
        if positions is not None and last is not None and last[1] is not None:
            dt = t - last[0]
            v = (abs(positions[0] - last[1][0]) / dt, abs(positions[1] - last[1][1]) / dt)
            if v[0] > self.speed_sanity[0] or v[1] > self.speed_sanity[1]:
                self._note("warning", "joint_sanity", f"ignored joint state: its positions mean {v[0]:.4g} m/s, "
                           f"{v[1]:.4g} rad/s since the last one, beyond the sanity bounds")
                return
        if positions is not None:
            self.rotation = positions[1]
        self.last_joint = (t, positions)
        if last is not None and last[1] is not None and positions is not None:
            # The motion between the two joint states, exactly as the encoders counted it.
            t0, p0 = last[0], last[1]
            mean = ((positions[0] - p0[0]) / (t - t0), (positions[1] - p0[1]) / (t - t0))
            if self.inputs_t and self.inputs_t[-1] >= t0:
                self.inputs_u[-1] = mean  # replaces the reported speed that started there
            else:
                self.inputs_t.append(t0)
                self.inputs_u.append(mean)
        self.inputs_t.append(t)  # from t on: the reported speed until the next joint state
        self.inputs_u.append((float(u[0]), float(u[1])))
        if self.t_filter is None:
            self.t_filter = t
        self.joint_wall = wall
        if len(self.inputs_t) > MAX_INPUTS:
            del self.inputs_t[:1000], self.inputs_u[:1000]
        self.drain()

    def on_measurement(self, t: float, z: FloatArray) -> None:
        """A tracker position ``z`` (m) captured at ``t``."""
        if self.t_filter is not None and t < self.t_filter:
            self._note("warning", "pose_old", "tracker pose older than the filter: ignored")
            return
        insort(self.pending, (float(t), np.asarray(z, dtype=float)), key=lambda m: m[0])
        self.drain()

    def joints_silent(self, wall: float) -> bool:
        """No joint state for more than ``input_wait_s`` of wall time (or none yet)."""
        return self.joint_wall is None or wall - self.joint_wall > self.input_wait_s

    # ------------------------------------------------------------------ filtering
    def _speeds_at(self, t: float) -> tuple[float, float]:
        i = bisect_right(self.inputs_t, t) - 1
        return self.inputs_u[i] if i >= 0 else (0.0, 0.0)

    def _advance(self, ekf: NeedleEKF, t0: float, t1: float) -> None:
        """Predict ``ekf`` from t0 to t1 with the speeds applied in between (piecewise constant)."""
        i = bisect_right(self.inputs_t, t0)
        t = t0
        for tk in self.inputs_t[i:]:
            if tk >= t1:
                break
            ekf.predict(tk - t, *self._speeds_at(t))
            t = tk
        ekf.predict(t1 - t, *self._speeds_at(t))

    def drain(self, force: bool = False) -> None:
        """Filter the waiting measurements whose inputs have arrived.

        With ``force`` (the joint states have stopped) the rest too.
        """
        while self.pending:
            t = self.pending[0][0]
            covered = bool(self.inputs_t) and self.inputs_t[-1] >= t
            if not covered and not force:
                return
            if not covered:
                self.late += 1
                self._note("warning", "inputs_late", f"joint states up to {t:.3f} s did not come within "
                           f"input_wait_s: the last known speeds are used ({self.late} so far)")
            self._filter(*self.pending.pop(0))

    def _filter(self, t: float, z: FloatArray) -> None:
        if self.t_filter is None:
            self.t_filter = t
        if t < self.t_filter:
            return
        was_confirmed = self.ekf.confirmed
        try:
            self._advance(self.ekf, self.t_filter, t)
            upd = self.ekf.update(z, reacquire_hint(self.entry, z, self.rotation))
        except InputError as exc:
            self._note("error", "step_failed", f"EKF step failed: {exc}")
            return
        self.t_filter = t
        if upd.reinitialized:
            self._note("warning", "reinitialised", f"{self.ekf.cfg.reacquire_after} measurements in a row gated "
                       f"out (NIS {upd.nis:.1f} > {self.ekf.gate:.1f}): filter re-initialised on the measurement; "
                       "no estimate until it is confirmed", throttle=False)
        elif not upd.accepted:
            self._note("warning", "gated_out", f"measurement gated out (NIS {upd.nis:.1f} > {self.ekf.gate:.1f})")
        if upd.accepted:
            self.t_meas = t
        if not self.ekf.confirmed:
            self.mode = "acquiring"
            return
        if not was_confirmed:
            self._note("info", "confirmed", f"track confirmed ({self.ekf.cfg.confirm_after} measurements in a "
                       "row agree): publishing estimates", throttle=False)
        self.mode = "tracking"
        if upd.accepted:
            self._estimates.append(Estimate(t, self.ekf.g.copy(), self.ekf.P.copy()))

    def tick(self, now: float, wall: float) -> None:
        """Called at the tracker's rate: filter what waited too long, predict in a drop-out.

        During a drop-out it publishes a prediction (or, past ``stale_timeout_s``, withholds
        estimates).
        """
        if self.t_filter is None:
            return
        flowing = not self.joints_silent(wall)
        # While joint states flow, "now" is the newest of them: the clock runs ahead of queued
        # data under a backlog, and a drop-out must be judged, and a prediction made, by the
        # data, with speeds known up to its time.
        if flowing and self.inputs_t:
            now = self.inputs_t[-1]
        self.drain(force=not flowing)
        if self.t_meas is None or not self.ekf.confirmed:
            # No estimate before a confirmed track: nothing may move on the prior alone.
            if now - self.t_filter > self.stale_timeout_s:
                self.mode = "stale"
            return
        since = now - self.t_meas
        if since < 1.5 * self.tracker_period_s:
            return
        if since > self.stale_timeout_s:
            if self.mode != "stale":
                self._note("warning", "withheld",
                           f"no tracker data for {since:.2f} s: estimates withheld until it returns", throttle=False)
            self.mode = "stale"
            return
        self.mode = "predicting"
        ahead = copy.deepcopy(self.ekf)
        try:
            self._advance(ahead, self.t_filter, now)
        except InputError as exc:
            self._note("error", "prediction_failed", f"EKF prediction failed: {exc}")
            return
        self._estimates.append(Estimate(now, ahead.g.copy(), ahead.P.copy(), predicted=True))
