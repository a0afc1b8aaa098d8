"""The target-point task's parameters, per-finger controller, metrics and trace.

The flat parameters are shared by the nodes and the experiment mode; the per-finger
controller is what a ``target_finger_controller`` process runs; the trace is left behind for
figures.

Each finger's controller sees the target measurement, the reference and the contact plan (the
three push directions). It runs the same target PI law as the other two — so all three compute
the same desired force from the same data — and applies its own push-only share, through its
own passivity port. The one state the three must share is the PI integral: each publishes its
own ("its law") and hears the other two (:meth:`TargetFinger.hear`). A finger integrates only
while it hears both others, pulls its integral to the three's mean, and a (re)started finger
takes the others' integral before it integrates (see :class:`TargetFinger`).
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from pliant_core.deformable.mesh import points_in_polygon
from pliant_core.errors import ConfigError, InputError, PlanningError
from pliant_core.params import Param, resolve_table
from pliant_core.target_point.contacts import ContactPlan, optimal_contacts
from pliant_core.target_point.control import PassivityPort, TargetGains, TargetPI

FloatArray = NDArray[np.float64]

TARGET_CONTROLS = ("pi", "passivity")

PLANNER_PARAMS: dict[str, Param] = {
    "goal": Param([0.012, 0.009], "where the target point is to go [x, y], m (world frame)"),
    "speed": Param(0.01, "reference speed along the straight line from the start to the goal, m/s", 1e-6, 10.0),
    "reference_rate_hz": Param(100.0, "rate of target/desired, Hz", 1.0, 10000.0),
    "task_duration_s": Param(6.0, "sim time from the start of the motion to the end of the task, s", 0.1, 1e6),
    "min_separation": Param(1, "chosen contacts are at least this many boundary points apart", 1, 1000),
    "finger_namespace": Param("/finger_{k}", "namespace of finger k's controller, whose target/port this node "
                              "reads for the metrics ({k} = 0, 1, 2)"),
    "settle_s": Param(0.3, "wait this long after the fingers are placed before the motion starts, s", 0.0, 100.0),
    "arm_timeout_s": Param(30.0, "wall time to wait, once the fingers are placed, for every finger controller to "
                                 "hold the plan and a measurement (then the task fails), s", 0.1, 3600.0),
}

CONTROL_PARAMS: dict[str, Param] = {
    "finger": Param(0, "which of the three planned contacts this controller drives (0, 1, 2)", 0, 2),
    "control_rate_hz": Param(100.0, "largest control rate, in the measurements' own time: one answered per 1/rate, Hz",
                             1.0, 10000.0),
    "target_control": Param("pi", "pi (baseline, observer only) | passivity (observer + passivity controller)",
                            choices=TARGET_CONTROLS),
    "target_kp": Param(TargetGains.kp, "target position gain, N/m", 0.0, 1e6),
    "target_ki": Param(TargetGains.ki, "target integral gain, N/(m·s)", 0.0, 1e6),
    "target_kd": Param(TargetGains.kd, "target damping gain, N·s/m", 0.0, 1e5),
    "preload": Param(TargetGains.preload, "least push of each finger (keeps it in contact; its squeeze bends a soft "
                     "object's response, so keep it small), N", 0.0, 100.0),
    "target_force_limit": Param(TargetGains.force_limit, "largest push of a finger, N", 1e-6, 1e5),
    "target_integral_limit": Param(TargetGains.integral_limit, "largest integral contribution, N", 1e-6, 1e5),
    "velocity_floor": Param(1e-4, "passivity controller: low-velocity floor of α = −E/(ΔT v²), m/s", 1e-9, 10.0),
    "damping_cap": Param(200.0, "passivity controller: largest damping α, N·s/m", 1e-6, 1e7),
    "peer_timeout_s": Param(0.25, "the integral holds while another finger's law is older than this in "
                                  "measurement time (laws go out every peer_timeout_s / 2.5), s", 0.01, 100.0),
    "finger_namespace": Param("/finger_{k}", "namespace of finger k's controller, whose target/law the other two "
                              "hear ({k} = 0, 1, 2)"),
}

# Controller parameters that take effect while it runs (the node's live parameters) → TargetGains fields.
LIVE_GAINS = {"target_kp": "kp", "target_ki": "ki", "target_kd": "kd", "preload": "preload",
              "target_force_limit": "force_limit", "target_integral_limit": "integral_limit"}
LAWS_PER_TIMEOUT = 2.5  # a finger sends its law (target/law) every peer_timeout_s / 2.5 of measurement time


def plan_contacts(boundary: FloatArray, normals: FloatArray, start: FloatArray, goal: FloatArray, *,
                  min_separation: int = 1) -> ContactPlan:
    """The contact plan for moving the target from ``start`` to ``goal``.

    Raises:
        ConfigError: the goal is not two finite numbers.
        PlanningError: the goal is outside the object or where the target already is.
    """
    s, g = np.asarray(start, dtype=float).reshape(-1), np.asarray(goal, dtype=float).reshape(-1)
    if g.size != 2 or not np.all(np.isfinite(g)):
        raise ConfigError(f"goal must be [x, y] with finite numbers (m), got {goal!r}")
    if not points_in_polygon(g[None, :], np.asarray(boundary, dtype=float))[0]:
        raise PlanningError(f"goal ({g[0]:.4g}, {g[1]:.4g}) m is outside the object: the target cannot go there")
    if float(np.linalg.norm(g - s)) < 1e-9:
        raise PlanningError(f"goal ({g[0]:.4g}, {g[1]:.4g}) m is where the target already is: nothing to move")
    return optimal_contacts(boundary, normals, g - s, min_separation=min_separation)



def plan_state(plan: ContactPlan) -> dict[str, Any]:
    """A contact plan as arrays (a checkpoint)."""
    return {"indices": np.asarray(plan.indices, dtype=np.int64), "points": plan.points,
            "directions": plan.directions, "shares": plan.shares, "cost": plan.cost}


def plan_from_state(d: Mapping[str, Any]) -> ContactPlan:
    """The plan a :func:`plan_state` describes (a checkpoint's), checked."""
    idx = [int(i) for i in np.asarray(d["indices"]).reshape(-1)]
    pts, dirs = np.asarray(d["points"], dtype=float), np.asarray(d["directions"], dtype=float)
    if len(idx) != 3 or pts.shape != (3, 2) or dirs.shape != (3, 2) or not np.all(np.isfinite(pts)):
        raise ValueError(f"checkpoint plan: {len(idx)} indices, points {pts.shape}, directions {dirs.shape}; "
                         "needs 3, (3, 2), (3, 2) finite")
    return ContactPlan(indices=(idx[0], idx[1], idx[2]), points=pts, directions=dirs,
                       shares=np.asarray(d["shares"], dtype=float), cost=float(d["cost"]))


class TargetFinger:
    """One finger's target controller: the target PI law, this finger's share, its port.

    ``update`` takes the measured target position with its time (s) and the reference; the
    target velocity is differenced from successive measurements (the measured dt), the
    reference velocity is given. After a gap in the measurements longer than ten control
    periods (a restarted simulator or driver) it starts differencing anew: nothing is integrated
    across time it did not see (``gaps`` counts them).

    The integral is the three fingers' shared state. Each finger's law (:meth:`shared`: its integral at
    the measurement time it answered, and whether it agrees with the others) goes to the other
    two, which :meth:`hear` it:

    - **Conditional integration.** A finger integrates only while it has heard both others within
      ``peer_timeout_s`` of the measurement it answers. While one is silent (its controller
      died, stalled or has not started) its finger is held or pushes nothing, the loop is open,
      and integrating would wind up against it: a fault run with a controller down 4.6 s wound
      the other two up to 0.5 N, and the target was flung 47 mm off when it came back.
    - **Agreement.** On each law heard, a finger moves its integral by a third of the difference
      with that peer's integral at the same measurement time, so the three go to their mean:
      samples dropped or answered at different times never leave them apart.
    - **Joining.** A finger that starts from a checkpoint (:meth:`restore`, kept seconds before)
      does not agree yet: before it integrates it takes the mean of the agreeing peers' integrals
      (all three's mean when none agrees). ``frozen_s`` counts the measurement time held,
      ``joined`` is how it joined (None until then).
    """

    def __init__(self, index: int, directions: FloatArray, params: Mapping[str, Any]) -> None:
        p = resolve_table(CONTROL_PARAMS, {**params, "finger": index}, "finger_controller (target)")
        u = np.asarray(directions, dtype=float)
        if u.shape != (3, 2) or not np.all(np.isfinite(u)):
            raise InputError(f"contact plan must give 3 finite push directions, got shape {u.shape}")
        self.index = index
        self.u = u / np.linalg.norm(u, axis=1, keepdims=True)
        self._u_own = tuple(self.u[index].tolist())  # this finger's push direction, as floats
        self.passivity = p["target_control"] == "passivity"
        gains = TargetGains(kp=p["target_kp"], ki=p["target_ki"], kd=p["target_kd"], preload=p["preload"],
                            force_limit=p["target_force_limit"], integral_limit=p["target_integral_limit"])
        try:
            self.law = TargetPI(self.u, gains)
        except PlanningError as exc:
            raise InputError(f"contact plan: {exc}") from None
        self.port = PassivityPort(0.01, velocity_floor=p["velocity_floor"], damping_cap=p["damping_cap"])
        self.t_prev: float | None = None
        self.x_prev: FloatArray | None = None
        self.force = 0.0
        self.max_gap_s = 10.0 / p.control_rate_hz
        self.gaps = 0
        self.peer_timeout_s = p.peer_timeout_s
        self.law_period_s = self.peer_timeout_s / LAWS_PER_TIMEOUT
        self.law_sent: float | None = None  # measurement time of the last law sent
        self.peers: dict[int, tuple[float, FloatArray, bool]] = {}  # finger → (stamp, integral, agrees)
        self.unused: set[int] = set()  # peers whose latest law has not been agreed with yet
        # Own (stamp, integral - history_shift): the corrections agree() makes move every kept
        # integral, which the shift does at once (rebuilding the 64 entries took ~45 µs a law).
        self.history: deque[tuple[float, FloatArray]] = deque(maxlen=64)
        self.history_shift = np.zeros(2)
        self.agrees = True
        self.joined: str | None = None
        self.frozen_s = 0.0
        self.held_s = 0.0  # measurement time held since the integral last ran

    def state(self) -> dict[str, Any]:
        """What this finger's law has accumulated (a checkpoint).

        The plan's directions, the integral, the observer's energy and the last force. The
        three fingers run the same law on the same data, so they agree on the desired force
        only while their integrals agree: a respawned controller that started its integral at
        zero pushed its share of another force than the other two (a target fault run flung
        the target 47 mm off).
        """
        return {"u": self.u, "integral": self.law.integral.copy(), "energy": self.port.energy, "force": self.force,
                "gaps": self.gaps}

    def restore(self, state: Mapping[str, Any]) -> None:
        """Carry on from :meth:`state` of the same plan (else ConfigError).

        The first measurement after it only primes the velocity, as after a gap: nothing is
        integrated across the outage.
        """
        u = np.asarray(state["u"], dtype=float)
        if u.shape != self.u.shape or not np.allclose(u, self.u, atol=1e-9):
            raise ConfigError("the checkpoint belongs to another contact plan")
        integral = np.asarray(state["integral"], dtype=float).reshape(-1)
        if integral.shape != (2,) or not np.all(np.isfinite(integral)):
            raise ConfigError(f"checkpoint integral must be 2 finite numbers, got {integral!r}")
        energy, force = float(state["energy"]), float(state["force"])
        if not (math.isfinite(energy) and math.isfinite(force)):
            raise ConfigError("checkpoint energy and force must be finite")
        self.law.integral = integral
        self.port.energy, self.force, self.gaps = energy, max(force, 0.0), int(state["gaps"])
        self.t_prev = self.x_prev = None
        self.agrees, self.joined = False, None  # kept a while ago: the others integrated on since
        self.history.clear()

    def shared(self) -> tuple[FloatArray, bool]:
        """(integral ∫e m·s, agrees): this finger's law for the other two, as of its last answer."""
        return self.law.integral.copy(), self.agrees

    def set_gains(self, **changes: float) -> None:
        """New values of some of the law's gains (TargetGains field names), from the next update.

        The integral is kept as ∫e (m·s), so a new ki scales its contribution.
        """
        self.law.g = replace(self.law.g, **{k: float(v) for k, v in changes.items()})

    def law_due(self, t: float) -> bool:
        """Whether the law answering measurement time ``t`` goes to the peers.

        The first answer does, then one every ``law_period_s`` of measurement time. By time, not by answers: laws sent
        every tenth answer came every 0.4 s from a controller answering at 25 Hz (a loaded host),
        beyond the peers' 0.25 s timeout, and held their integral 3.2 s of an 8.3 s run.
        """
        if self.law_sent is None or t < self.law_sent or t - self.law_sent >= self.law_period_s - 1e-9:
            self.law_sent = t
            return True
        return False

    def hear(self, finger: int, t: float, integral: FloatArray, agrees: bool) -> None:
        """Finger ``finger``'s law at its measurement time ``t`` (InputError when malformed)."""
        value = np.asarray(integral, dtype=float).reshape(-1)
        if finger == self.index or finger not in (0, 1, 2):
            raise InputError(f"law of finger {finger!r}: the peers of finger {self.index} are the other two of 0, 1, 2")
        if value.shape != (2,) or not np.all(np.isfinite(value)) or not math.isfinite(t):
            raise InputError(f"law of finger {finger}: needs a finite stamp and 2 finite numbers, got {integral!r}")
        limit = self.law.g.integral_limit / max(self.law.g.ki, 1e-12)
        if float(np.linalg.norm(value)) > limit * (1.0 + 1e-9):
            raise InputError(f"law of finger {finger}: integral {np.linalg.norm(value):.4g} m·s is beyond the "
                             f"integral limit {limit:.4g} m·s (target_integral_limit / target_ki)")
        if finger in self.peers and t < self.peers[finger][0]:
            return  # older than what was heard: out of order
        self.peers[finger] = (float(t), value, bool(agrees))
        self.unused.add(finger)

    def peers_heard(self, t: float) -> bool:
        """Both other fingers' laws heard within peer_timeout_s of measurement time t."""
        return not self.silent_peers(t)

    def silent_peers(self, t: float) -> dict[int, float]:
        """The peers not heard within peer_timeout_s of measurement time t.

        Returns:
            Each such peer → how old its latest law is, s (inf when none was heard).
        """
        return {j: (t - self.peers[j][0]) if j in self.peers else math.inf
                for j in range(3) if j != self.index and not (j in self.peers
                                                              and t - self.peers[j][0] <= self.peer_timeout_s)}

    def own_integral_at(self, t: float) -> FloatArray | None:
        """This finger's integral as it was at stamp t (the latest at or before it), if kept."""
        for stamp, value in reversed(self.history):  # the peers' stamps are recent: from the newest
            if stamp <= t + 1e-12:
                return value + self.history_shift
        return None

    def join(self, t: float, e: FloatArray) -> None:
        """Take the agreeing peers' integral (all three's mean when none agrees).

        It is carried from their stamps to t (the previous sample: this one's interval is
        integrated next) at e.
        """
        others = [self.peers[j] for j in range(3) if j != self.index]
        agreeing = [(tj, v) for tj, v, ok in others if ok]
        if agreeing:
            self.law.integral = np.mean([v + e * max(t - tj, 0.0) for tj, v in agreeing], axis=0)
            self.joined = "peers"
        else:
            self.law.integral = np.mean([self.law.integral] + [v for _, v, _ in others], axis=0)
            self.joined = "mean of three"
        self.agrees = True
        self.unused.clear()

    def agree(self) -> None:
        """A third of each new peer law's difference at its own stamp: the three go to their mean.

        The kept history moves with the correction, so a late law is not counted twice.
        """
        step = np.zeros(2)
        for j in sorted(self.unused):
            tj, value, ok = self.peers[j]
            mine = self.own_integral_at(tj)
            if ok and mine is not None:
                step += (value - mine) / 3.0
        self.unused.clear()
        if np.any(step):
            self.law.integral = self.law.integral + step
            self.history_shift = self.history_shift + step

    def update(self, t: float, x: FloatArray, x_d: FloatArray, v_d: FloatArray) -> float:
        """Push force of this finger, N (≥ 0), along its direction ``u[index]``."""
        x = np.asarray(x, dtype=float)
        for name, a in (("target position", x), ("reference position", x_d), ("reference velocity", v_d)):
            if np.shape(a) != (2,) or not math.isfinite(a[0]) or not math.isfinite(a[1]):
                raise InputError(f"target controller: {name} must be 2 finite numbers, got {a!r}")
        if self.t_prev is None or self.x_prev is None:
            self.t_prev, self.x_prev = t, x
            return self.force
        dt = t - self.t_prev
        if dt <= 0:
            return self.force  # time did not advance (paused or a repeated sample)
        if dt > self.max_gap_s:
            self.gaps += 1
            self.t_prev, self.x_prev = t, x
            return self.force
        x0, x1 = x.tolist()
        p0, p1 = self.x_prev.tolist()
        v = ((x0 - p0) / dt, (x1 - p1) / dt)  # floats: numpy's per-call cost on 2-vectors dominated
        self.t_prev, self.x_prev = t, x
        x_d = np.asarray(x_d, float)
        heard = self.peers_heard(t)
        if heard and not self.agrees:
            self.join(t - dt, x_d - x)
        elif heard:
            self.agree()
        if heard:
            self.held_s = 0.0
        else:
            self.frozen_s += dt
            self.held_s += dt
        lam = self.law.update(x, v, x_d, v_d, dt, integrate=heard)
        self.history.append((t, self.law.integral - self.history_shift))
        u0, u1 = self._u_own
        port_velocity = u0 * (float(v_d[0]) - v[0]) + u1 * (float(v_d[1]) - v[1])
        self.force = self.port.step(float(lam[self.index]), port_velocity, dt, enabled=self.passivity)
        return self.force


def share_laws(fingers: list[TargetFinger], t: float) -> None:
    """Each finger hears the other two's law at measurement time t.

    What target/law carries in the graph; the experiment mode calls it when
    :meth:`TargetFinger.law_due`, as the nodes publish.
    """
    laws = [f.shared() for f in fingers]
    for f in fingers:
        for g, (integral, agrees) in zip(fingers, laws, strict=True):
            if g is not f:
                f.hear(g.index, t, integral, agrees)


def line_offsets(x: FloatArray, a: FloatArray, b: FloatArray) -> tuple[float, float]:
    """(sideways, beyond) of point ``x`` against the straight move a → b, m.

    Its distance from the line through a and b, and how far past b along it (0 short of b).
    (|x − a|, 0) when a = b.
    """
    x, a, b = (np.asarray(v, dtype=float) for v in (x, a, b))
    d = b - a
    length = float(np.linalg.norm(d))
    if length == 0.0:
        return float(np.linalg.norm(x - a)), 0.0
    d = d / length
    r = x - a
    along = float(r @ d)
    return abs(float(r[0] * d[1] - r[1] * d[0])), max(0.0, along - length)


@dataclass
class TargetMetrics:
    """The run's numbers, fed as data arrives (in any order, from any finger).

    With ``start``
    (where the line to the goal begins), since the motion began (``t0``): ``path_deviation`` is
    the target's largest distance from the line start → goal (how straight it went), and
    ``overshoot`` the farthest it went past the goal along it.
    """

    goal: FloatArray
    t0: float = 0.0
    error: float = math.nan
    within_since: float | None = None
    min_energy: float = math.inf
    peak_force: float = 0.0
    max_pull: float = 0.0
    start: FloatArray | None = None
    path_deviation: float = 0.0
    overshoot: float = 0.0

    def observe_target(self, t: float, x: FloatArray) -> float:
        """Take the target's position at ``t``; returns its distance from the goal, m."""
        if self.start is not None and t >= self.t0:
            sideways, beyond = line_offsets(x, self.start, self.goal)
            self.path_deviation = max(self.path_deviation, sideways)
            self.overshoot = max(self.overshoot, beyond)
        self.error = float(np.linalg.norm(np.asarray(x) - self.goal))
        if self.error <= 1e-3:
            if self.within_since is None:
                self.within_since = t
        else:
            self.within_since = None
        return self.error

    def observe_port(self, energy: float, force: float) -> None:
        """Take a finger's observer energy (J) and force (N)."""
        self.min_energy = min(self.min_energy, energy)
        self.peak_force = max(self.peak_force, force)

    def observe_contacts(self, along: FloatArray) -> None:
        """Contact forces along the push directions, N (negative = pulling)."""
        self.max_pull = max(self.max_pull, float(np.max(-np.asarray(along), initial=0.0)))

    def state(self) -> dict[str, Any]:
        """The metrics as numbers (a checkpoint: see :mod:`pliant_core.checkpoint`)."""
        return {"goal": self.goal, "t0": self.t0, "error": self.error,
                "within_since": math.nan if self.within_since is None else self.within_since,
                "min_energy": self.min_energy, "peak_force": self.peak_force, "max_pull": self.max_pull,
                "start": np.full(2, np.nan) if self.start is None else np.asarray(self.start, dtype=float),
                "path_deviation": self.path_deviation, "overshoot": self.overshoot}

    @classmethod
    def from_state(cls, d: Mapping[str, Any]) -> TargetMetrics:
        """The metrics a :meth:`state` describes (a checkpoint's)."""
        within = float(d["within_since"])
        start = np.asarray(d.get("start", np.full(2, np.nan)), dtype=float)
        return cls(goal=np.asarray(d["goal"], dtype=float), t0=float(d["t0"]), error=float(d["error"]),
                   within_since=None if math.isnan(within) else within, min_energy=float(d["min_energy"]),
                   peak_force=float(d["peak_force"]), max_pull=float(d["max_pull"]),
                   start=None if np.isnan(start).any() else start,
                   path_deviation=float(d.get("path_deviation", 0.0)), overshoot=float(d.get("overshoot", 0.0)))

    def summary(self) -> dict[str, float]:
        """The run's metrics by name (the summary's ``metrics``)."""
        return {
            "target_error_final_m": self.error,
            "time_to_1mm_s": self.within_since - self.t0 if self.within_since is not None else math.nan,
            "min_observer_energy_j": self.min_energy if math.isfinite(self.min_energy) else math.nan,
            "peak_finger_force_n": self.peak_force,
            "max_pull_force_n": self.max_pull,
            **({"path_deviation_max_m": self.path_deviation, "overshoot_max_m": self.overshoot}
               if self.start is not None else {}),
        }


@dataclass
class TargetTrace:
    """What a target run leaves for figures (``target_trace.npz``)."""

    label: str
    boundary_initial: FloatArray
    contacts: FloatArray
    directions: FloatArray
    start: FloatArray
    goal: FloatArray
    t: list[float] = field(default_factory=list)
    target: list[FloatArray] = field(default_factory=list)
    desired: list[FloatArray] = field(default_factory=list)
    ports: dict[int, list[tuple[float, float, float, float]]] = field(default_factory=dict)  # t, E, α, f

    def add_port(self, k: int, t: float, energy: float, alpha: float, force: float) -> None:
        """Record finger ``k``'s port at ``t``: observer energy (J), damping and force (N)."""
        self.ports.setdefault(k, []).append((t, energy, alpha, force))

    def state(self) -> dict[str, Any]:
        """The trace as named arrays (what ``save`` writes; a checkpoint holds the same)."""
        arrays: dict[str, Any] = {f"port{k}": np.asarray(v, dtype=float).reshape(-1, 4)
                                  for k, v in self.ports.items()}
        arrays.update(label=np.array(self.label), boundary_initial=self.boundary_initial, contacts=self.contacts,
                      directions=self.directions, start=self.start, goal=self.goal, t=np.asarray(self.t),
                      target=np.asarray(self.target).reshape(-1, 2), desired=np.asarray(self.desired).reshape(-1, 2))
        return arrays

    @classmethod
    def from_state(cls, d: Mapping[str, Any]) -> TargetTrace:
        """The trace a :meth:`state` (or a saved file's arrays) describes."""
        ports = {int(k[4:]): [tuple(r) for r in np.asarray(d[k]).tolist()] for k in d if k.startswith("port")}
        return cls(label=str(d["label"]), boundary_initial=d["boundary_initial"], contacts=d["contacts"],
                   directions=d["directions"], start=d["start"], goal=d["goal"], t=np.asarray(d["t"]).tolist(),
                   target=list(np.asarray(d["target"]).reshape(-1, 2)),
                   desired=list(np.asarray(d["desired"]).reshape(-1, 2)), ports=ports)

    def save(self, path: Path) -> Path:
        """Write the trace to ``path`` (.npz, folders made); returns it."""
        path.parent.mkdir(parents=True, exist_ok=True)
        np.savez(path, **self.state())
        return path

    @classmethod
    def load(cls, path: Path) -> TargetTrace:
        """The trace saved at ``path``."""
        with np.load(path) as d:
            return cls.from_state({k: d[k] for k in d.files})
