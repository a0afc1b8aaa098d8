"""Target-point control with three pushing fingers.

- :class:`LineTrajectory`: straight line from start to goal at a limited speed.
- :class:`TargetPI`: desired force on the target F = Kp e + Ki ∫e + Kd ė (e = x_d − x),
  allocated push-only to the three fingers (:func:`~pliant_core.target_point.contacts.allocate`).
- :class:`PassivityPort`: one finger's time-domain passivity observer and controller
  (Hannaford–Ryu form, non-collocated): the port is the finger's push force f ≥ 0 and the
  conjugate velocity v = u·(ẋ_d − ẋ) of the target along its push direction u.
      E(n) = E(n−1) + ΔT f'(n) v(n)
  When E would fall below zero, the controller adds damping α = −E_obs/(ΔT v²) (with a
  low-velocity floor and a cap) — f' = f + α v — and if the capped α is not enough it lowers
  the force to the most that keeps E(n) ≥ 0 (never below 0 N: still push-only). Hence
  E(n) ≥ 0 at every step.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from pliant_core.errors import ConfigError, InputError
from pliant_core.target_point.contacts import PushAllocator

FloatArray = NDArray[np.float64]
Vec2 = FloatArray | Sequence[float]  # a 2-vector: an array or two floats


@dataclass(frozen=True)
class LineTrajectory:
    """The reference: from ``start`` to ``goal`` at ``speed``, starting at ``t0``."""

    start: tuple[float, float]
    goal: tuple[float, float]
    speed: float = 0.01      # m/s
    t0: float = 0.0          # s

    def __post_init__(self) -> None:
        if not (math.isfinite(self.speed) and self.speed > 0):
            raise ConfigError(f"trajectory speed must be > 0 m/s, got {self.speed!r}")

    @property
    def duration(self) -> float:
        """Time from start to goal, s."""
        return float(np.linalg.norm(np.subtract(self.goal, self.start))) / self.speed

    def at(self, t: float) -> tuple[FloatArray, FloatArray]:
        """(position m, velocity m/s) at time t."""
        a, b = np.asarray(self.start, float), np.asarray(self.goal, float)
        dist = float(np.linalg.norm(b - a))
        if dist == 0:
            return a, np.zeros(2)
        s = min(max((t - self.t0) * self.speed, 0.0), dist)
        direction = (b - a) / dist
        moving = 0.0 < (t - self.t0) * self.speed < dist
        return a + s * direction, direction * (self.speed if moving else 0.0)


@dataclass(frozen=True)
class TargetGains:
    """Gains and limits of the target-point law."""

    kp: float = 25.0            # N/m
    ki: float = 50.0            # N/(m·s)
    # Off by default: the target velocity is differenced from positions, and a D term on it
    # made 1–3 of 16 seeded moves stall 0.5–2.7 mm short (the object's own damping suffices).
    kd: float = 0.0             # N·s/m
    # The preload's squeeze pre-stresses a soft object: 0.2 N on the default disc (50 N/m springs)
    # turned its response to the push, and the target wandered 5–10 mm off its line (stiffer
    # objects do not); 0.02 N keeps the fingers in contact and the path within 0.3 mm.
    preload: float = 0.02       # N, least push of each finger (keeps contact)
    force_limit: float = 10.0   # N per finger
    integral_limit: float = 5.0  # N


class TargetPI:
    """Target position PI(D), push-only allocation to three fingers."""

    def __init__(self, directions: FloatArray, gains: TargetGains | None = None) -> None:
        self.u = np.asarray(directions, dtype=float)
        self.allocate = PushAllocator(self.u)  # PlanningError for directions that cannot push every way
        self.g = gains or TargetGains()
        self.integral = np.zeros(2)

    def update(self, x: Vec2, v: Vec2, x_d: Vec2, v_d: Vec2, dt: float, *, integrate: bool = True) -> FloatArray:
        """Push forces (3,) N ≥ 0 for the three fingers.

        ``integrate`` False holds the integral (conditional integration: the loop is open
        somewhere, e.g. a finger is not acting).
        """
        for name, a in (("target position", x), ("target velocity", v), ("desired", x_d)):
            if np.shape(a) != (2,) or not math.isfinite(a[0]) or not math.isfinite(a[1]):
                raise InputError(f"target controller: {name} must be 2 finite numbers")
        g = self.g
        # In Python floats: on 2-vectors numpy's per-call cost was most of this law's time.
        ex, ey = float(x_d[0]) - float(x[0]), float(x_d[1]) - float(x[1])
        ix, iy = self.integral.tolist()
        if integrate:
            ix, iy = ix + ex * dt, iy + ey * dt
        lim = g.integral_limit / max(g.ki, 1e-12)
        norm = math.hypot(ix, iy)
        if norm > lim:
            ix, iy = ix * (lim / norm), iy * (lim / norm)
        self.integral = np.array((ix, iy))
        fx = g.kp * ex + g.ki * ix + g.kd * (float(v_d[0]) - float(v[0]))
        fy = g.kp * ey + g.ki * iy + g.kd * (float(v_d[1]) - float(v[1]))
        lam = self.allocate.shares(fx, fy, g.preload)
        top = max(lam)
        if top > g.force_limit:
            k = g.force_limit / top
            lam = (lam[0] * k, lam[1] * k, lam[2] * k)
        return np.array(lam)


class PassivityPort:
    """Passivity observer + controller of one finger's port."""

    def __init__(self, dt: float, *, velocity_floor: float = 1e-4, damping_cap: float = 200.0) -> None:
        if not (dt > 0 and velocity_floor > 0 and damping_cap > 0):
            raise ConfigError("passivity port: dt, velocity_floor and damping_cap must be > 0")
        self.dt, self.v_floor, self.alpha_max = dt, velocity_floor, damping_cap
        self.energy = 0.0
        self.alpha = 0.0

    def step(self, force: float, velocity: float, dt: float | None = None, *, enabled: bool = True) -> float:
        """The force to apply (≥ 0). With ``enabled`` False it only observes (PI baseline)."""
        h = self.dt if dt is None else dt
        f = max(float(force), 0.0)
        observed = self.energy + h * f * velocity
        self.alpha = 0.0
        if enabled and observed < 0.0:
            alpha = min(-observed / (h * max(velocity * velocity, self.v_floor**2)), self.alpha_max)
            f_new = max(f + alpha * velocity, 0.0)
            if self.energy + h * f_new * velocity < 0.0:
                # The capped damping was not enough: the most force that keeps E ≥ 0.
                f_new = max(0.0, min(f_new, self.energy / (h * -velocity))) if velocity < 0 else f_new
            self.alpha = (f_new - f) / velocity if velocity != 0 else 0.0
            f = f_new
        self.energy += h * f * velocity
        return f
