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
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from pliant_core.errors import ConfigError, InputError

FloatArray = NDArray[np.float64]
MODES = ("pi", "pd", "robust", "position")


@dataclass(frozen=True)
class FingerGains:
    kp: float = 150.0            # N/m
    ki: float = 300.0            # N/(m·s)
    kd: float = 6.0              # N·s/m
    rho: float = 0.2             # N, robust term magnitude
    epsilon: float = 0.001       # m, boundary layer of the robust term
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

    def __init__(self, n: int, gains: FingerGains | None = None, mode: str = "robust") -> None:
        if mode not in MODES:
            raise ConfigError(f"finger control mode {mode!r} not in {MODES}")
        self.n, self.mode = n, mode
        self.g = gains or FingerGains()
        self.integral = np.zeros((n, 2))
        self.saturated = np.zeros(n, dtype=bool)

    def reset(self) -> None:
        self.integral[:] = 0.0
        self.saturated[:] = False

    def update(self, p: FloatArray, v: FloatArray, p_d: FloatArray, dt: float,
               feedforward: FloatArray | None = None) -> FloatArray:
        """Force commands (n, 2) N — or, in ``position`` mode, position targets (m)."""
        for name, arr in (("position", p), ("velocity", v), ("desired", p_d)):
            if np.shape(arr) != (self.n, 2) or not np.all(np.isfinite(arr)):
                raise InputError(f"finger controller: {name} must be finite with shape ({self.n}, 2)")
        if not (math.isfinite(dt) and dt > 0):
            raise InputError(f"finger controller: dt must be > 0 s, got {dt!r}")
        if self.mode == "position":
            return np.array(p_d, dtype=float)
        g = self.g
        err = np.asarray(p) - np.asarray(p_d)
        u = -g.kp * err - g.kd * np.asarray(v)
        if feedforward is not None:
            u = u + feedforward
        if self.mode in ("pi", "robust"):
            # Conditional integration: integrate unless saturated and the error would push further.
            push = np.einsum("ij,ij->i", -err, u) > 0
            grow = ~(self.saturated & push)
            self.integral[grow] += err[grow] * dt
            lim = g.integral_limit / max(g.ki, 1e-12)
            mag = np.linalg.norm(self.integral, axis=1)
            over = mag > lim
            self.integral[over] *= (lim / mag[over])[:, None]
            u = u - g.ki * self.integral
        if self.mode == "robust":
            norm = np.linalg.norm(err, axis=1)
            u = u - g.rho * err / np.maximum(norm, g.epsilon)[:, None]
        mag = np.linalg.norm(u, axis=1)
        self.saturated = mag > g.force_limit
        u[self.saturated] *= (g.force_limit / mag[self.saturated])[:, None]
        return np.asarray(u)
