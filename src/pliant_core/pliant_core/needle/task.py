"""The needle-insertion task's flat parameters, builders and experiment loop.

One parameter table per node: the nodes declare them and the experiment mode reads the same
files. The experiment loop steps actuator and true needle, tracker, EKF and controller in
one process, deterministic per seed.
"""

from __future__ import annotations

import math
from bisect import bisect_right
from collections import deque
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from pliant_core.contract import COMMANDERS_TEXT
from pliant_core.errors import ConfigError, InputError
from pliant_core.needle.control import NeedleSteering, SteeringConfig, required_curvature, stop_distance
from pliant_core.needle.devices import (
    Actuator,
    ActuatorLimits,
    TrackerConfig,
    TrackerSim,
    dropout_start_probability,
)
from pliant_core.needle.ekf import EkfConfig, NeedleEKF, nees
from pliant_core.needle.kinematics import pose_from_q, step_pose
from pliant_core.needle.sequencer import EkfSequencer
from pliant_core.needle.supervisor import NeedleSupervisor
from pliant_core.params import Param, Values, resolve_table

FloatArray = NDArray[np.float64]

ENTRY_PARAMS: dict[str, Param] = {
    "entry_position": Param([0.0, 0.0, 0.0], "needle tip at the start [x, y, z], m (world)"),
    "entry_orientation": Param([0.0, 0.0, 0.0], "tip orientation at the start [α, β, γ] rad, R = Rx(α) Ry(β) Rz(γ)"),
}
ACTUATOR_PARAMS: dict[str, Param] = {
    **ENTRY_PARAMS,
    "backend": Param("sim", "device backend by entry-point name (group pliant.drivers.needle_actuator): sim = the "
                     "needle in tissue, or an installed driver"),
    "true_curvature": Param(10.0, "sim: the needle's real curvature in this tissue, 1/m", 0.0, 1000.0),
    "travel": Param(0.2, "insertion stage travel, m", 1e-3, 10.0),
    "max_speed": Param(0.01, "insertion speed limit, m/s", 1e-6, 1.0),
    "max_accel": Param(0.05, "insertion acceleration limit, m/s²", 1e-6, 100.0),
    "max_rotation_speed": Param(2 * math.pi, "rotation speed limit, rad/s", 1e-3, 1000.0),
    "max_rotation_accel": Param(60.0, "rotation acceleration limit, rad/s²", 1e-3, 1e5),
    "command_timeout_s": Param(0.3, "no command for this long → decelerate to rest, s", 1e-3, 100.0),
    "rate_hz": Param(200.0, "integration rate, Hz", 1.0, 10000.0),
    "publish_rate_hz": Param(100.0, "joint states, ground truth and /clock rate, Hz", 1.0, 10000.0),
    "real_time_factor": Param(1.0, "sim seconds per wall second", 0.01, 100.0),
    "publish_clock": Param(True, "publish /clock (sim time) and stamp with it"),
    "commanders": Param("", COMMANDERS_TEXT),
}
TRACKER_PARAMS: dict[str, Param] = {
    "backend": Param("sim", "device backend by entry-point name (group pliant.drivers.tracker): sim (noisy "
                     "samples of the ground truth), ndi (NDI Aurora/Polaris/Vega), or an installed driver"),
    "rate_hz": Param(40.0, "sampling rate, Hz", 0.1, 1000.0),
    "sigma": Param(0.5e-3, "sim: position noise per axis, m", 0.0, 0.1),
    "angle_sigma": Param(0.005, "sim: orientation noise, rad", 0.0, 1.0),
    "dropout_probability": Param(0.02, "sim: chance that a drop-out starts at a sample", 0.0, 0.99),
    "dropout_mean_samples": Param(4.0, "sim: mean drop-out length, samples", 1.0, 1e4),
    "dropout_fraction": Param(-1.0, "sim: long-run fraction of the samples lost to drop-outs, replacing "
                                    "dropout_probability when set (-1 = use dropout_probability)", -1.0, 0.95),
    "latency_s": Param(0.01, "sim: delay between capture and publication, s", 0.0, 1.0),
    "volume_min": Param([-0.25, -0.25, -0.1], "sim: measurement volume, lower corner [x, y, z] m"),
    "volume_max": Param([0.25, 0.25, 0.4], "sim: measurement volume, upper corner [x, y, z] m"),
    "seed": Param(1, "sim: seed of the noise", 0, 2**31 - 1),
}
EKF_PARAMS: dict[str, Param] = {
    **ENTRY_PARAMS,
    "curvature": Param(10.0, "the model's (nominal) needle curvature, 1/m", 0.0, 1000.0),
    "measurement_sigma": Param(0.5e-3, "tracker position noise assumed, m", 1e-7, 0.1),
    "q_position": Param(3e-5, "process noise of x, y, z, m/√s", 1e-9, 1.0),
    "q_angle": Param(0.003, "process noise of the orientation (rotation about each world axis), rad/√s", 1e-9, 10.0),
    "gate_probability": Param(0.9999, "χ²(3) gate of the NIS (outliers beyond are rejected)", 0.51, 0.9999999),
    "initial_position_std": Param(0.5e-3, "initial position uncertainty, m", 1e-7, 1.0),
    "initial_angle_std": Param(0.02, "initial orientation uncertainty, rad", 1e-7, 3.0),
    "max_substep": Param(0.025, "sub-step of the covariance prediction, s", 1e-5, 1.0),
    "reacquire_after": Param(10, "this many gated-out measurements in a row → re-initialise on the measurement "
                             "(a restarted or diverged filter)", 1, 100000),
    "confirm_after": Param(5, "accepted measurements in a row before estimates are published after a start or "
                           "re-initialisation (until then the controller holds still)", 1, 100000),
    "adaptive_noise": Param(True, "estimate the tracker noise from the innovations (covariance matching), "
                            "starting at measurement_sigma: for trackers whose noise is not known"),
    "noise_time_constant_s": Param(0.5, "forgetting time of the noise estimate, s", 1e-3, 1e4),
    "sigma_min": Param(0.05e-3, "lower bound of the noise estimate, m", 1e-7, 0.1),
    "sigma_max": Param(3e-3, "upper bound of the noise estimate (measurements beyond what it explains teach "
                       "nothing), m", 1e-7, 0.1),
    "reacquire_position_std": Param(2e-3, "position uncertainty after a re-initialisation, m", 1e-7, 1.0),
    "reacquire_angle_std": Param(0.1, "angle uncertainty after a re-initialisation (heading along the chord from "
                                 "the entry, γ from the stage's rotation), rad", 1e-7, 3.0),
}
# How the EKF is fed (pliant_core.needle.sequencer.EkfSequencer): the needle_ekf node's and
# experiment mode's alike.
SEQUENCER_PARAMS: dict[str, Param] = {
    "tracker_rate_hz": Param(40.0, "expected tracker rate (predictions are published when it falls silent), Hz",
                             0.1, 1000.0),
    "input_wait_s": Param(0.5, "joint states silent this long (wall time) → waiting measurements use the last "
                          "known speeds, s", 0.0, 10.0),
    "stale_timeout_s": Param(0.25, "no measurement for this long → no estimate published, diagnostics WARN, s",
                             1e-3, 100.0),
}
CONTROLLER_PARAMS: dict[str, Param] = {
    "curvature": EKF_PARAMS["curvature"],
    "insertion_speed": Param(0.005, "insertion speed, m/s", 1e-6, 1.0),
    "max_rotation_speed": Param(2 * math.pi, "largest rotation speed commanded, rad/s", 1e-3, 1000.0),
    "pole": Param(150.0, "triple pole of the plane-holding law (per m of insertion), 1/m", 1e-3, 1e5),
    "rho": Param(30.0, "robust term against curvature error, 1/m²", 0.0, 1e7),
    "epsilon": Param(0.05, "boundary layer of the robust term", 1e-9, 1e6),
    "flip_band": Param(0.03, "hysteresis of the in-plane bending side, rad", 1e-6, 1.0),
    "reachable_margin": Param(0.7, "targets needing more than this × the curvature are unreachable", 0.01, 1.0),
    "max_insertion": Param(0.15, "maximum insertion length, m", 1e-3, 10.0),
    "retarget_distance": Param(0.5e-3, "re-plan the plane when the target leaves it by this, m", 1e-7, 1.0),
    "control_rate_hz": Param(50.0, "control rate while no new estimate comes (each estimate is answered at once), "
                                   "Hz", 1.0, 10000.0),
    "stale_timeout_s": Param(0.5, "estimate older than this (against the newest joint state's stamp, else the "
                             "node clock) → stop the needle, s", 1e-3, 100.0),
    "start_delay_s": Param(0.0, "wait this long (node clock) after the first estimate before inserting, s",
                           0.0, 3600.0),
    "braking_accel": Param(0.05, "the stage's deceleration on a stop command (its max_accel), m/s²: the insertion "
                           "stops its braking distance before the target's plane", 1e-6, 100.0),
    "command_latency_s": Param(0.02, "from the newest joint state to a command taking effect (transport, the "
                               "stage's cycle), s: the insertion also stops this much travel early", 0.0, 1.0),
}
TARGET_PARAMS: dict[str, Param] = {
    "target": Param([0.006, -0.008, 0.08], "target position [x, y, z], m (world)"),
    "drift": Param([0.0, 0.0, 0.0], "target velocity from tissue deformation [vx, vy, vz], m/s"),
    "publish_rate_hz": Param(10.0, "target publishing rate, Hz", 0.1, 1000.0),
}


def entry_pose(p: Mapping[str, Any]) -> FloatArray:
    """The 4 × 4 entry pose of ``entry_position`` and ``entry_orientation`` (α, β, γ)."""
    pos, ori = [float(v) for v in p["entry_position"]], [float(v) for v in p["entry_orientation"]]
    if len(pos) != 3 or len(ori) != 3:
        raise ConfigError("entry_position and entry_orientation must have 3 numbers each")
    return pose_from_q(np.array(pos + ori))


def make_actuator(p: Values) -> Actuator:
    """The actuation unit with the limits of ACTUATOR_PARAMS ``p``."""
    return Actuator(ActuatorLimits(travel=p["travel"], max_speed=p["max_speed"], max_accel=p["max_accel"],
                                   max_rotation_speed=p["max_rotation_speed"],
                                   max_rotation_accel=p["max_rotation_accel"],
                                   command_timeout_s=p["command_timeout_s"]))


def make_tracker(p: Values) -> TrackerSim:
    """The simulated tracker of TRACKER_PARAMS ``p`` (seeded)."""
    lo, hi = [float(v) for v in p["volume_min"]], [float(v) for v in p["volume_max"]]
    if len(lo) != 3 or len(hi) != 3 or any(a >= b for a, b in zip(lo, hi, strict=True)):
        raise ConfigError(f"volume_min {lo} must be below volume_max {hi} on every axis (3 numbers each)")
    fraction = float(p.get("dropout_fraction", -1.0))
    if -1.0 < fraction < 0.0:
        raise ConfigError(f"dropout_fraction must be -1 (use dropout_probability) or in [0, 0.95], got {fraction!r}")
    start = (dropout_start_probability(fraction, p["dropout_mean_samples"]) if fraction >= 0.0
             else p["dropout_probability"])
    cfg = TrackerConfig(sigma=p["sigma"], angle_sigma=p["angle_sigma"], dropout_probability=start,
                        dropout_mean_samples=p["dropout_mean_samples"], volume_min=(lo[0], lo[1], lo[2]),
                        volume_max=(hi[0], hi[1], hi[2]))
    return TrackerSim(cfg, np.random.default_rng(p["seed"]))


def make_ekf(p: Values) -> NeedleEKF:
    """The EKF of EKF_PARAMS ``p``, started at the entry pose."""
    cfg = EkfConfig(kappa=p["curvature"], sigma=p["measurement_sigma"], q_position=p["q_position"],
                    q_angle=p["q_angle"], gate_probability=p["gate_probability"], max_substep=p["max_substep"],
                    reacquire_after=p.reacquire_after, confirm_after=p.confirm_after,
                    reacquire_position_std=p["reacquire_position_std"], reacquire_angle_std=p["reacquire_angle_std"],
                    adaptive_noise=p.adaptive_noise, noise_time_constant_s=p["noise_time_constant_s"],
                    sigma_min=p["sigma_min"], sigma_max=p["sigma_max"])
    P0 = np.diag([p["initial_position_std"] ** 2] * 3 + [p["initial_angle_std"] ** 2] * 3)
    return NeedleEKF(None, P0, cfg, g0=entry_pose(p))



def make_sequencer(ekf: NeedleEKF, p: Values, sp: Values,
                   speed_sanity: tuple[float, float] = (math.inf, math.inf)) -> EkfSequencer:
    """The sequencer feeding ``ekf``.

    EKF_PARAMS ``p`` give the entry pose, SEQUENCER_PARAMS ``sp`` the rest; joint states
    implying speeds beyond ``speed_sanity`` (m/s, rad/s) are ignored.
    """
    return EkfSequencer(ekf, entry_pose(p), tracker_rate_hz=sp.tracker_rate_hz,
                        input_wait_s=sp.input_wait_s, stale_timeout_s=sp.stale_timeout_s,
                        speed_sanity=speed_sanity)

def make_steering(p: Values) -> NeedleSteering:
    """The steering law of CONTROLLER_PARAMS ``p``."""
    return NeedleSteering(SteeringConfig(
        kappa=p["curvature"], insertion_speed=p["insertion_speed"], max_rotation_speed=p["max_rotation_speed"],
        pole=p["pole"], rho=p["rho"], epsilon=p["epsilon"], flip_band=p["flip_band"],
        reachable_margin=p["reachable_margin"], max_insertion=p["max_insertion"],
        retarget_distance=p["retarget_distance"],
        stop_distance=stop_distance(p["insertion_speed"], p["braking_accel"], p["command_latency_s"])))


def orientation_error(R_true: FloatArray, R_est: FloatArray) -> float:
    """Angle of R_trueᵀ R_est, rad."""
    c = (float(np.trace(R_true.T @ R_est)) - 1.0) / 2.0
    return math.acos(max(-1.0, min(1.0, c)))


class TruthHistory:
    """The true tip poses of a run, by stamp, for judging estimates at their own stamps.

    :meth:`at` gives the truth at ``t`` only where it is known there: a sample at ``t``, or two
    samples at most ``max_gap_s`` apart around it (position interpolated, orientation of the
    nearer one). Across a longer gap in the truth (samples lost, a subscription matched late)
    it gives None rather than a pose from another time: a loaded run once judged estimates
    against a truth 0.27 s away and reported 1 mm of "EKF error".
    """

    def __init__(self, max_gap_s: float, keep: int = 4000) -> None:
        if not (math.isfinite(max_gap_s) and max_gap_s > 0):
            raise ConfigError(f"max_gap_s must be a positive finite number, got {max_gap_s!r}")
        self.max_gap_s = float(max_gap_s)
        self.keep = int(keep)
        self.t: list[float] = []
        self.g: list[FloatArray] = []

    def __bool__(self) -> bool:
        return bool(self.t)

    @property
    def newest(self) -> float:
        """Stamp of the newest sample (−inf when there is none)."""
        return self.t[-1] if self.t else -math.inf

    @property
    def last(self) -> FloatArray | None:
        """The newest sample's pose (None when there is none)."""
        return self.g[-1] if self.g else None

    def append(self, t: float, g: FloatArray) -> None:
        """A sample stamped ``t``, not older than the newest (InputError otherwise)."""
        if self.t and t < self.t[-1]:
            raise InputError(f"truth stamped {t:.6f} s is older than the newest, {self.t[-1]:.6f} s")
        self.t.append(float(t))
        self.g.append(np.asarray(g, dtype=float))
        if len(self.t) > 2 * self.keep:
            del self.t[:self.keep], self.g[:self.keep]

    def at(self, t: float, final: bool = False) -> FloatArray | None:
        """The true pose at ``t``, or None where the truth is not known there.

        Past the newest sample it waits (None) unless ``final``: then the newest within
        ``max_gap_s`` serves.
        """
        i = bisect_right(self.t, t + 1e-9) - 1
        if i < 0:
            return None
        t0, g0 = self.t[i], self.g[i]
        if t - t0 <= 1e-9:
            return g0
        if i + 1 == len(self.t):
            return g0 if final and t - t0 <= self.max_gap_s else None
        t1, g1 = self.t[i + 1], self.g[i + 1]
        if t1 - t0 > self.max_gap_s:
            return None
        w = (t - t0) / (t1 - t0)
        g = (g0 if w <= 0.5 else g1).copy()
        g[:3, 3] = (1.0 - w) * g0[:3, 3] + w * g1[:3, 3]
        return g


@dataclass
class NeedleTrace:
    """One insertion's true, estimated and measured tip paths, for the figures."""

    label: str
    target: FloatArray
    t: list[float] = field(default_factory=list)
    true: list[FloatArray] = field(default_factory=list)
    estimate: list[FloatArray] = field(default_factory=list)
    measured: list[FloatArray] = field(default_factory=list)      # NaN rows during drop-outs
    depth: list[float] = field(default_factory=list)
    open_loop: FloatArray | None = None                           # true path without feedback

    def save(self, path: Path) -> Path:
        """Write the trace to ``path`` (.npz, folders made); returns it."""
        path.parent.mkdir(parents=True, exist_ok=True)
        np.savez(path, label=np.array(self.label), target=self.target, t=np.asarray(self.t),
                 true=np.asarray(self.true).reshape(-1, 3), estimate=np.asarray(self.estimate).reshape(-1, 3),
                 measured=np.asarray(self.measured).reshape(-1, 3), depth=np.asarray(self.depth),
                 open_loop=self.open_loop if self.open_loop is not None else np.zeros((0, 3)))
        return path

    @classmethod
    def load(cls, path: Path) -> NeedleTrace:
        """The trace saved at ``path``."""
        with np.load(path) as d:
            return cls(label=str(d["label"]), target=d["target"], t=d["t"].tolist(), true=list(d["true"]),
                       estimate=list(d["estimate"]), measured=list(d["measured"]), depth=d["depth"].tolist(),
                       open_loop=d["open_loop"])


@dataclass
class NeedleResult:
    """One insertion: its metrics, trace, why it stopped and the inputs it commanded."""

    metrics: dict[str, float]
    trace: NeedleTrace
    stop: str
    message: str
    inputs: list[tuple[float, float, float]]    # (t, u1, u2) commanded


def run_needle_experiment(actuator: Mapping[str, Any], tracker: Mapping[str, Any], ekf: Mapping[str, Any],
                          controller: Mapping[str, Any], target: Mapping[str, Any], *, feedback: bool = True,
                          replay: list[tuple[float, float, float]] | None = None, label: str = "needle",
                          progress: Callable[[float, float], None] | None = None) -> NeedleResult:
    """One insertion in one process, as the graph runs it.

    ``feedback`` False with ``replay``: the commanded inputs of another run are played open
    loop (insertion without feedback).
    """
    ap = resolve_table(ACTUATOR_PARAMS, actuator, "needle_actuator")
    tp = resolve_table(TRACKER_PARAMS, tracker, "magnetic_tracker")
    ep = resolve_table({**EKF_PARAMS, **SEQUENCER_PARAMS}, ekf, "needle_ekf")
    cp = resolve_table(CONTROLLER_PARAMS, controller, "needle_controller")
    gp = resolve_table(TARGET_PARAMS, target, "needle_target")
    act, trk, filt, steer = make_actuator(ap), make_tracker(tp), make_ekf(ep), make_steering(cp)
    # The EKF is fed as the needle_ekf node feeds it: joint states as they come, each tracker
    # pose latency_s after its capture, the sequencer ticked at the tracker's rate.
    seq = make_sequencer(filt, ep, ep)
    g = entry_pose(ap)
    kappa = ap["true_curvature"]
    t0_target = np.asarray(gp["target"], float)
    drift = np.asarray(gp["drift"], float)
    if t0_target.shape != (3,) or drift.shape != (3,):
        raise ConfigError("target and drift must have 3 numbers each")
    dt = 1.0 / ap["rate_hz"]
    n_track = max(1, round(1.0 / (tp["rate_hz"] * dt)))
    n_ctrl = max(1, round(1.0 / (cp["control_rate_hz"] * dt)))
    trace = NeedleTrace(label=label, target=t0_target.copy())
    errs_pos: list[float] = []
    samples = lost = 0  # tracker samples taken, and those not visible (the realised lost fraction)
    errs_ang: list[float] = []
    nees_v: list[float] = []
    nis_v: list[float] = []
    inputs: list[tuple[float, float, float]] = []
    stop, message = "time_limit", ""
    replay_i = 0
    t = 0.0
    k = 0
    # As in the graph: the controller acts on the estimates the EKF publishes (confirmed ones
    # only), and its supervisor (the node's own code) carries each forward over the stage's
    # motion since (its joint states).
    sup = NeedleSupervisor(steer, cp)
    sup.on_joints(t, act.speed, (act.position, act.angle))
    seq.on_joints(t, (act.speed, act.rotation_speed), (act.position, act.angle), t)
    arriving: deque[tuple[float, float, FloatArray]] = deque()  # tracker poses on their way: (due, capture, z)
    truth: dict[float, FloatArray] = {}  # the true pose at each capture time, until its estimate is judged
    latest = np.full(3, np.nan)  # the newest estimate published (for the trace)
    filtered = 0  # measurements the filter has taken (accepted or rejected)
    limit_t = 3.0 * cp["max_insertion"] / cp["insertion_speed"] + 10.0
    answer = False  # a new estimate came: the controller answers it at once, as the node does
    while t < limit_t:
        target_now = t0_target + drift * t
        if feedback and (k % n_ctrl == 0 or answer):
            answer = False
            sup.on_target(target_now)
            d = sup.tick(t)
            if d.state == "stop":
                stop, message = d.stop, d.message
                break
            if d.state == "error":
                raise InputError(f"needle controller at t = {t:.3f} s: {d.message}")
            if d.state == "stale":
                message = d.message  # what held the needle, should the time limit end the run
            inputs.append((t, d.u1, d.u2))
            act.set_command(d.u1, d.u2, t)
        elif not feedback:  # each recorded command at its own time (they come at uneven times)
            assert replay is not None
            if replay_i >= len(replay) and (not replay or t >= replay[-1][0] + n_ctrl * dt - 1e-12):
                stop, message = "reached", "open-loop inputs played"  # the last one held a control period
                break
            if replay_i < len(replay) and replay[replay_i][0] <= t + 1e-12:
                while replay_i + 1 < len(replay) and replay[replay_i + 1][0] <= t + 1e-12:
                    replay_i += 1
                _, u1, u2 = replay[replay_i]
                replay_i += 1
                inputs.append((t, u1, u2))
                act.set_command(u1, u2, t)
        v, w = act.step(dt, t)
        g = step_pose(g, v, w, kappa, dt)
        t += dt
        k += 1
        sup.on_joints(t, act.speed, (act.position, act.angle))
        seq.on_joints(t, (act.speed, act.rotation_speed), (act.position, act.angle), t)
        if k % n_track == 0:
            s = trk.sample(g)
            samples += 1
            lost += 0 if s.visible else 1
            if s.visible:
                arriving.append((t + tp["latency_s"], t, s.position))
                truth[t] = g.copy()
                trace.measured.append(s.position)
            else:
                trace.measured.append(np.full(3, np.nan))
        while arriving and arriving[0][0] <= t + 1e-12:
            _, seen_t, z = arriving.popleft()
            seq.on_measurement(seen_t, z)
        if k % n_track == 0:
            seq.tick(t, t)
        if filt.accepted + filt.rejected > filtered:
            filtered = filt.accepted + filt.rejected
            nis_v.append(filt.last_nis)
        for e in seq.take()[0]:
            answer = answer or sup.on_estimate(e.t, e.g) is None
            latest = e.g[:3, 3].copy()
            true_g = truth.pop(e.t, None) if not e.predicted else None
            if true_g is not None:  # the filter's error at its measurement times
                errs_pos.append(float(np.linalg.norm(e.g[:3, 3] - true_g[:3, 3])))
                errs_ang.append(orientation_error(true_g[:3, :3], e.g[:3, :3]))
                nees_v.append(nees(true_g, e.g, e.P))
        for old in [c for c in truth if c < t - 1.0]:
            del truth[old]  # (measurements rejected or still unconfirmed: never judged)
        if k % n_track == 0:
            trace.t.append(t)
            trace.true.append(g[:3, 3].copy())
            trace.estimate.append(latest.copy())
            trace.depth.append(act.position)
            if progress is not None and len(trace.t) % round(tp["rate_hz"]) == 0:
                progress(t, float(np.linalg.norm(g[:3, 3] - target_now)))
    if stop == "time_limit":
        message = f"no stop within {limit_t:.0f} s" + (f" (last held: {message})" if message else "")
    # The stage brakes to rest after the last command, as a real one does; the tip error counts there.
    act.set_command(0.0, 0.0, t)
    while (act.speed or act.rotation_speed) and t < limit_t + 10.0:
        v, w = act.step(dt, t)
        g = step_pose(g, v, w, kappa, dt)
        t += dt
    target_end = t0_target + drift * t
    trace.target = target_end
    tip_err = float(np.linalg.norm(g[:3, 3] - target_end))
    metrics = {
        "tip_error_m": tip_err,
        "ekf_position_rmse_m": float(np.sqrt(np.mean(np.square(errs_pos)))) if errs_pos else math.nan,
        "ekf_orientation_rmse_rad": float(np.sqrt(np.mean(np.square(errs_ang)))) if errs_ang else math.nan,
        "insertion_length_m": act.position,
        "nees_mean": float(np.mean(nees_v)) if nees_v else math.nan,
        "nis_mean": float(np.mean(nis_v)) if nis_v else math.nan,
        "ekf_rejected": float(filt.rejected),
        "ekf_reinitialized": float(filt.reinitialized),
        "ekf_sigma_m": filt.sigma,
        "rotation_saturations": float(steer.saturations),
        "reached": 1.0 if stop == "reached" else 0.0,
        "actuator_commands_clamped": float(act.clamped),
        "actuator_commands_refused": float(act.rejected),
        "tracker_lost_fraction": lost / samples if samples else math.nan,
    }
    return NeedleResult(metrics=metrics, trace=trace, stop=stop, message=message, inputs=inputs)


def feasible_target(rng: np.random.Generator, kappa_min: float, *, margin: float = 0.5,
                    depth: tuple[float, float] = (0.06, 0.1), lateral: float = 0.02) -> FloatArray:
    """A seeded target ahead of the default entry that needs at most ``margin`` × ``kappa_min``."""
    for _ in range(10000):
        t = np.array([rng.uniform(-lateral, lateral), rng.uniform(-lateral, lateral), rng.uniform(*depth)])
        if required_curvature(np.eye(4), t) <= margin * kappa_min:
            return t
    raise ConfigError("no feasible target found for these bounds")
