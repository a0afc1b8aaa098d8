"""Finger control: each finger on its own, no communication between fingers.

Modes, per finger with position p, velocity v, desired contact p_d and ẽ = p − p_d:
- ``pd``:     u = u_ff − Kp ẽ − Kd v
- ``pi``:     u = u_ff − Kp ẽ − Ki ∫ẽ dt − Kd v           (Kd is a small damping term)
- ``robust``: the PI law plus Δv = −ρ ẽ/|ẽ| when |ẽ| > ε, else −ρ ẽ/ε (boundary layer ε
  against chattering) — robustness to the model error in the feedforward u_ff;
- ``position``: no force law; the finger's own servo is sent p_d (position-based control).
Forces are limited to ``force_limit``; the integrator stops growing while the output is
saturated in the direction of the error (conditional-integration anti-windup) and is
clamped to ``integral_limit`` (N).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from pliant_core.errors import ConfigError, InputError

FloatArray = NDArray[np.float64]
MODES = ("pi", "pd", "robust", "position")
# Up to this many fingers the law runs in plain Python (one finger per node in decentralized
# control): numpy's per-call overhead made the vectorised law cost ~200 us for one finger on a
# 2 GHz core, the scalar one ~15 us. Both compute the same law (a test holds them together).
SCALAR_MAX_FINGERS = 4


@dataclass(frozen=True)
class FingerGains:
    """Gains and limits of the finger law (PI with a damping and a robust term)."""

    kp: float = 60.0             # N/m
    ki: float = 150.0            # N/(m·s)
    kd: float = 3.0              # N·s/m
    rho: float = 0.05            # N, robust term magnitude
    epsilon: float = 0.002       # m, boundary layer of the robust term
    force_limit: float = 10.0    # N
    integral_limit: float = 5.0  # N, largest integral contribution

    def __post_init__(self) -> None:
        for name in ("kp", "ki", "kd", "rho"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ConfigError(f"finger gain {name} must be a finite number >= 0, got {v!r}")
        for name in ("epsilon", "force_limit", "integral_limit"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ConfigError(f"finger gain {name} must be a finite number > 0, got {v!r}")


class FingerController:
    """Independent controllers for ``n`` fingers (vectorised, but no finger uses another's data)."""

    def __init__(self, n: int, gains: FingerGains | None = None, mode: str = "robust", *,
                 vectorised: bool | None = None) -> None:
        """The law for ``n`` fingers; ``mode`` one of MODES (``position``: position targets).

        ``vectorised``: compute with numpy (True) or finger by finger in plain Python (False);
        by default numpy above ``SCALAR_MAX_FINGERS`` fingers.
        """
        if mode not in MODES:
            raise ConfigError(f"finger control mode {mode!r} not in {MODES}")
        self.n, self.mode = n, mode
        self.scalar = n <= SCALAR_MAX_FINGERS if vectorised is None else not vectorised
        self.g = gains or FingerGains()
        self.integral = np.zeros((n, 2))
        self.saturated = np.zeros(n, dtype=bool)

    def reset(self) -> None:
        """Clear the integral and the saturation flags."""
        self.integral[:] = 0.0
        self.saturated[:] = False

    def set_gains(self, **changes: float) -> None:
        """New values of some gains (FingerGains field names), in effect from the next update.

        Raises:
            ConfigError: a value the gains refuse; nothing is changed then.
        """
        self.g = replace(self.g, **{k: float(v) for k, v in changes.items()})

    def update(self, p: FloatArray, v: FloatArray, p_d: FloatArray, dt: float,
               feedforward: FloatArray | None = None) -> FloatArray:
        """Force commands (n, 2) N — or, in ``position`` mode, position targets (m)."""
        scalar = self.scalar and self.mode != "position"
        for name, arr in (("position", p), ("velocity", v), ("desired", p_d)):
            # (the scalar law checks finiteness on its own copies of the values)
            if np.shape(arr) != (self.n, 2) or not (scalar or np.isfinite(arr).all()):
                raise InputError(f"finger controller: {name} must be finite with shape ({self.n}, 2)")
        if not (math.isfinite(dt) and dt > 0):
            raise InputError(f"finger controller: dt must be > 0 s, got {dt!r}")
        if self.mode == "position":
            return np.array(p_d, dtype=float)
        if scalar:
            return self._update_scalar(p, v, p_d, dt, feedforward)
        return self._update_vector(np.asarray(p, dtype=float), np.asarray(v, dtype=float),
                                   np.asarray(p_d, dtype=float), dt, feedforward)

    def _update_vector(self, p: FloatArray, v: FloatArray, p_d: FloatArray, dt: float,
                       feedforward: FloatArray | None) -> FloatArray:
        """:meth:`update` in numpy, for many fingers.

        Whole-array operations in place, one boolean index, the clamps as a scale factor (1
        within the limit, the same value as a masked update otherwise): ~33 us for 36 fingers
        on a 2 GHz core against ~68 with masked updates.
        """
        g = self.g
        err = p - p_d
        u = err * -g.kp
        u -= g.kd * v
        if feedforward is not None:
            u += feedforward
        ex, ey = err[:, 0], err[:, 1]
        if self.mode in ("pi", "robust"):
            # Conditional integration: integrate unless saturated and the error would push further.
            i = self.integral
            inc = err * dt
            inc[self.saturated & (ex * u[:, 0] + ey * u[:, 1] < 0)] = 0.0
            i += inc
            lim = g.integral_limit / max(g.ki, 1e-12)
            i *= (lim / np.maximum(np.hypot(i[:, 0], i[:, 1]), lim))[:, None]
            u -= g.ki * i
        if self.mode == "robust":
            u -= err * (g.rho / np.maximum(np.hypot(ex, ey), g.epsilon))[:, None]
        mag = np.hypot(u[:, 0], u[:, 1])
        self.saturated = mag > g.force_limit
        u *= (g.force_limit / np.maximum(mag, g.force_limit))[:, None]
        return u

    def _update_scalar(self, p: FloatArray, v: FloatArray, p_d: FloatArray, dt: float,
                       feedforward: FloatArray | None) -> FloatArray:
        """:meth:`update` for a few fingers, finger by finger (the same law, same state)."""
        g = self.g
        integrate, robust = self.mode in ("pi", "robust"), self.mode == "robust"
        lim = g.integral_limit / max(g.ki, 1e-12)
        pl, vl, dl = np.asarray(p).tolist(), np.asarray(v).tolist(), np.asarray(p_d).tolist()
        for name, rows in (("position", pl), ("velocity", vl), ("desired", dl)):
            if not all(math.isfinite(x) for row in rows for x in row):
                raise InputError(f"finger controller: {name} must be finite with shape ({self.n}, 2)")
        fl = np.asarray(feedforward).tolist() if feedforward is not None else None
        il, sl = self.integral.tolist(), self.saturated.tolist()
        out = []
        for i in range(self.n):
            ex, ey = pl[i][0] - dl[i][0], pl[i][1] - dl[i][1]
            ux, uy = -g.kp * ex - g.kd * vl[i][0], -g.kp * ey - g.kd * vl[i][1]
            if fl is not None:
                ux, uy = ux + fl[i][0], uy + fl[i][1]
            if integrate:
                ix, iy = il[i]
                if not (sl[i] and -ex * ux - ey * uy > 0):
                    ix, iy = ix + ex * dt, iy + ey * dt
                mag = math.sqrt(ix * ix + iy * iy)
                if mag > lim:
                    ix, iy = ix * (lim / mag), iy * (lim / mag)
                il[i] = [ix, iy]
                ux, uy = ux - g.ki * ix, uy - g.ki * iy
            if robust:
                d = max(math.sqrt(ex * ex + ey * ey), g.epsilon)
                ux, uy = ux - g.rho * ex / d, uy - g.rho * ey / d
            mag = math.sqrt(ux * ux + uy * uy)
            sl[i] = mag > g.force_limit
            if sl[i]:
                ux, uy = ux * (g.force_limit / mag), uy * (g.force_limit / mag)
            out.append([ux, uy])
        self.integral[:] = il
        self.saturated = np.array(sl, dtype=bool)
        return np.array(out, dtype=float).reshape(self.n, 2)
