"""Needle steering to a 3-D target.

Kallem–Cowan plane holding in a rotated target frame, in-plane side selection, robust term,
stop criteria.

Target frame T: its origin is the tip when the frame is (re)defined, z_T the tip heading,
and the target lies in the y–z plane on the −y side (where the bevel bends the needle with
γ = 0). In T the out-of-plane coordinates obey, in insertion length s,
    ξ₁ = x, ξ₂ = sin β, ξ₃ = κ cos β sin γ:  ξ₁′ = ξ₂, ξ₂′ = ξ₃,
    ξ₃′ = −κ² sin β + κ cos β cos γ (u₂/u₁),
so u₂ = u₁ (μ + κ̂² sin β) / (κ̂ cos β cos γ) with μ = −k·ξ + μ_rob,
μ_rob = −ρ sat(bᵀPξ/ε) (P from AᵀP + PA = −I, A the closed-loop chain), holds the needle in
the plane although the true κ differs from κ̂. ξ₃ = 0 at γ = 0 and at γ = π, so the same law
holds the plane while the needle bends toward −y_T or +y_T. Within the plane the bending side
follows the sign of ψ, the angle from the heading to the line of sight, with a hysteresis
band: the needle turns toward the target, then zig-zags about the line of sight. Switching
sides turns the bevel through γ = ±π/2, where the law is singular: there the rotation runs at
its limit (saturated, counted and reported) until the law can take over.

Latency: a tip estimate describes the tip when the tracker captured it, tens of ms before the
controller acts on it (tracker latency, transport, filtering). :class:`StageHistory` keeps the
stage's joint positions and carries the estimate forward to the newest of them over the motion
made since (exact for the model: one body twist per interval), so the law acts on the tip as it
is now. The insertion stops ``stop_distance`` before the target's plane: the stage's braking
distance plus what it travels while the stop command is on its way, so the tip comes to rest
in the plane rather than beyond it.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.linalg import solve_continuous_lyapunov

from pliant_core.errors import ConfigError, InputError
from pliant_core.needle.kinematics import exp_twist, q_from_pose

FloatArray = NDArray[np.float64]

STOP_REASONS = ("reached", "unreachable", "max_depth")


@dataclass(frozen=True)
class SteeringConfig:
    """The steering law's curvature, speeds, gains and stop criteria."""

    kappa: float = 1.0 / 0.1           # 1/m, the controller's (nominal) curvature
    insertion_speed: float = 0.005     # m/s
    max_rotation_speed: float = 2 * math.pi   # rad/s
    pole: float = 150.0                # 1/m, triple pole of the ξ chain (in insertion length)
    rho: float = 30.0                  # 1/m², robust term
    epsilon: float = 0.05              # boundary layer of the robust term (of bᵀPξ)
    flip_band: float = 0.03            # rad, hysteresis of the in-plane side
    reachable_margin: float = 0.7      # a target needing more than this × κ̂ is unreachable
    max_insertion: float = 0.15        # m
    retarget_distance: float = 0.5e-3  # m, redefine the frame when the target leaves its plane by this
    singular_cos: float = 0.2          # |cos β cos γ| below this: saturate
    stop_distance: float = 0.0         # m, stop this far before the target's plane (braking, latency)

    def __post_init__(self) -> None:
        for name in ("kappa", "insertion_speed", "max_rotation_speed", "pole", "epsilon", "flip_band",
                     "max_insertion", "retarget_distance", "singular_cos"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ConfigError(f"steering {name} must be > 0, got {v!r}")
        if not (math.isfinite(self.rho) and self.rho >= 0):
            raise ConfigError(f"steering rho must be >= 0, got {self.rho!r}")
        if not 0 < self.reachable_margin <= 1:
            raise ConfigError(f"steering reachable_margin must be in (0, 1], got {self.reachable_margin!r}")
        if not (math.isfinite(self.stop_distance) and self.stop_distance >= 0):
            raise ConfigError(f"steering stop_distance must be >= 0 m, got {self.stop_distance!r}")


TARGET_SANITY_M = 1.0  # no needle here reaches a target this far from the entry point: garbage or a bug


def target_problem(p: FloatArray, bound_m: float = TARGET_SANITY_M) -> str | None:
    """Why a target point may not be steered to, or None when it may.

    Not finite, or beyond the sanity bound, far above any insertion depth (1e300 used to end
    the controller in a singular solve).
    """
    p = np.asarray(p, dtype=float)
    if p.shape != (3,) or not np.all(np.isfinite(p)):
        return f"target {p.tolist()} is not a finite point"
    if float(np.max(np.abs(p))) > bound_m or float(np.linalg.norm(p)) > bound_m:  # (no overflow for 1e300)
        return f"target {p.tolist()} is farther than {bound_m:g} m from the origin"
    return None


def stop_distance(speed: float, braking_accel: float, command_latency_s: float) -> float:
    """Insertion between the decision to stop and rest, m.

    What the stage travels while the command is on its way (speed × latency) and while it
    brakes (speed² / (2 × deceleration)).
    """
    if not (speed >= 0 and braking_accel > 0 and command_latency_s >= 0):
        raise ConfigError(f"stop distance: speed {speed!r} m/s and latency {command_latency_s!r} s must be >= 0, "
                          f"braking_accel {braking_accel!r} m/s² > 0")
    return speed * command_latency_s + speed**2 / (2.0 * braking_accel)


class StageHistory:
    """The stage's joint positions (insertion s m, rotation θ rad) by time.

    The last ``horizon_s`` of them, to carry a tip pose captured earlier forward to the newest
    sample.
    """

    def __init__(self, horizon_s: float = 2.0) -> None:
        if not (math.isfinite(horizon_s) and horizon_s > 0):
            raise ConfigError(f"stage history horizon_s must be > 0, got {horizon_s!r}")
        self.horizon_s = horizon_s
        self.samples: deque[tuple[float, float, float]] = deque()

    @property
    def newest(self) -> float | None:
        """Stamp of the newest sample, s (None when there is none)."""
        return self.samples[-1][0] if self.samples else None

    def add(self, t: float, s: float, theta: float) -> bool:
        """Append a sample; returns False (ignored) for a stamp not after the newest or a non-finite value."""
        if not (math.isfinite(t) and math.isfinite(s) and math.isfinite(theta)):
            return False
        if self.samples and t <= self.samples[-1][0]:
            return False
        self.samples.append((t, s, theta))
        while self.samples[0][0] < t - self.horizon_s:
            self.samples.popleft()
        return True

    def covers(self, t: float) -> bool:
        """``t`` lies within the samples held."""
        return bool(self.samples) and self.samples[0][0] <= t <= self.samples[-1][0]

    def _at(self, t: float) -> tuple[float, float]:
        prev = self.samples[0]
        for cur in self.samples:
            if cur[0] >= t:
                if cur[0] == prev[0]:
                    return cur[1], cur[2]
                w = (t - prev[0]) / (cur[0] - prev[0])
                return prev[1] + w * (cur[1] - prev[1]), prev[2] + w * (cur[2] - prev[2])
            prev = cur
        return prev[1], prev[2]

    def propagate(self, g: FloatArray, t0: float, kappa: float) -> FloatArray:
        """Tip pose ``g`` (at time t0) carried to the newest sample with curvature ``kappa``.

        Per interval between samples, insertion Δs bends by κΔs while the bevel turns Δθ. A t0
        outside the history (too old, or ahead of it) returns ``g`` unchanged.
        """
        if not self.covers(t0):
            return np.asarray(g, dtype=float)
        s, th = self._at(t0)
        out = np.asarray(g, dtype=float)
        for tk, sk, thk in self.samples:
            if tk <= t0:
                continue
            ds, dth = sk - s, thk - th
            out = out @ exp_twist(np.array([0.0, 0.0, ds, kappa * ds, 0.0, dth]))
            s, th = sk, thk
        return out


@dataclass(frozen=True)
class Command:
    """Speeds to command, whether they saturated, and why the insertion ends (if it does)."""

    u1: float                  # m/s
    u2: float                  # rad/s
    saturated: bool = False
    stop: str | None = None    # one of STOP_REASONS when the insertion ends
    message: str = ""


def required_curvature(g: FloatArray, target: FloatArray) -> float:
    """Curvature of the circle tangent to the tip heading through the target, 1/m.

    Infinite when the target is not ahead.
    """
    d = np.asarray(target, float) - g[:3, 3]
    ahead = float(d @ g[:3, 2])
    if ahead <= 0:
        return math.inf
    lateral = float(np.linalg.norm(d - ahead * g[:3, 2]))
    return 2.0 * lateral / float(d @ d)


class NeedleSteering:
    """The steering law (module text): speeds from the estimated tip pose and the target."""

    def __init__(self, config: SteeringConfig | None = None) -> None:
        self.cfg = c = config or SteeringConfig()
        lam = c.pole
        self.k = np.array([lam**3, 3 * lam**2, 3 * lam])
        A = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], -self.k])
        # Scale ξ to comparable units (ξ₁·λ², ξ₂·λ, ξ₃) before the Lyapunov weighting.
        self.scale = np.array([lam**2, lam, 1.0])
        As = np.diag(self.scale) @ A @ np.diag(1.0 / self.scale)
        self.P = solve_continuous_lyapunov(As.T, -np.eye(3))
        self.frame: FloatArray | None = None
        self.side = 1.0
        self.saturations = 0
        self.insertion = 0.0
        self.done: str | None = None

    def reset(self) -> None:
        """Forget the target frame, side, depth and stop: a new insertion."""
        self.frame, self.side, self.saturations, self.insertion, self.done = None, 1.0, 0, 0.0, None

    def _define_frame(self, g: FloatArray, target: FloatArray) -> None:
        p, z = g[:3, 3], g[:3, 2]
        d = target - p
        lateral = d - float(d @ z) * z
        h = float(np.linalg.norm(lateral))
        y = -lateral / h if h > 1e-9 else g[:3, 1].copy()
        x = np.cross(y, z)
        T = np.eye(4)
        T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = x, y, z, p
        self.frame = T

    def update(self, g: FloatArray, target: FloatArray, ds: float = 0.0, lead: float = 0.0) -> Command:
        """Speeds for tip pose ``g`` (estimated) and ``target`` (m).

        ``ds`` = insertion since the last call (m), for the depth limit; ``lead`` = insertion
        already made beyond ``g`` that the caller knows of but ``g`` does not hold yet (m; e.g.
        its data's queueing lag times the speed), added to the stop distance.
        """
        c = self.cfg
        target = np.asarray(target, dtype=float).reshape(-1)
        if target.shape != (3,) or not np.all(np.isfinite(target)):
            raise InputError(f"needle target must be 3 finite coordinates (m), got {target!r}")
        if not np.all(np.isfinite(g)):
            raise InputError("needle tip pose is not finite")
        if self.done:
            return Command(0.0, 0.0, stop=self.done, message="insertion ended")
        self.insertion += max(ds, 0.0)
        if self.insertion >= c.max_insertion:
            return self._stop("max_depth", f"maximum insertion {c.max_insertion * 1e3:.1f} mm reached")
        d = target - g[:3, 3]
        if self.frame is None and float(d @ g[:3, 2]) <= 0.0:
            return self._stop("unreachable", "the target is behind the needle tip")
        early = c.stop_distance + max(lead, 0.0)
        if float(d @ g[:3, 2]) <= early:
            return self._stop("reached", f"target plane reached, {np.linalg.norm(d) * 1e3:.2f} mm from the target "
                              "by the estimate"
                              + (f" (stopping {early * 1e3:.2f} mm before it)" if early else ""))
        if self.frame is None:
            need = required_curvature(g, target)
            if need > c.reachable_margin * c.kappa:
                return self._stop("unreachable", f"target needs curvature {need:.3g} 1/m; the needle gives "
                                  f"{c.kappa:.3g} 1/m (at most {c.reachable_margin:g} × κ̂ is steerable)")
            self._define_frame(g, target)
        assert self.frame is not None
        Tinv = np.linalg.inv(self.frame)
        t_T = Tinv[:3, :3] @ target + Tinv[:3, 3]
        if abs(t_T[0]) > c.retarget_distance:  # the target moved out of the plane: rotate the frame
            self._define_frame(g, target)
            Tinv = np.linalg.inv(self.frame)
            t_T = Tinv[:3, :3] @ target + Tinv[:3, 3]
        q = q_from_pose(Tinv @ g)
        x, y, z, a, b, gam = q
        # In-plane side: ψ > 0 when the target is toward −y of the heading (γ = 0 bends there).
        psi = math.atan2(-(t_T[1] - y), t_T[2] - z) - a
        psi = (psi + math.pi) % (2 * math.pi) - math.pi
        if abs(psi) > math.pi / 2:
            return self._stop("unreachable", f"the target is {math.degrees(psi):.0f}° off the heading")
        if self.side > 0 and psi < -c.flip_band:
            self.side = -1.0
        elif self.side < 0 and psi > c.flip_band:
            self.side = 1.0
        u1 = c.insertion_speed
        kap = c.kappa
        gam_des = 0.0 if self.side > 0 else math.pi
        off = (gam - gam_des + math.pi) % (2 * math.pi) - math.pi
        cb, cg = math.cos(b), math.cos(gam)
        if abs(cb * cg) < c.singular_cos or abs(off) > math.pi / 2:
            # Turning the bevel over (or through the singularity): rotate at the limit.
            self.saturations += 1
            return Command(u1, -math.copysign(c.max_rotation_speed, off), saturated=True)
        xi = np.array([x, math.sin(b), kap * cb * math.sin(gam)])
        s = float(self.P[2] @ (self.scale * xi)) / c.epsilon
        mu = -float(self.k @ xi) - c.rho * max(-1.0, min(1.0, s))
        u2 = u1 * (mu + kap**2 * math.sin(b)) / (kap * cb * cg)
        if abs(u2) > c.max_rotation_speed:
            self.saturations += 1
            return Command(u1, math.copysign(c.max_rotation_speed, u2), saturated=True)
        return Command(u1, u2)

    def _stop(self, reason: str, message: str) -> Command:
        self.done = reason
        return Command(0.0, 0.0, stop=reason, message=message)


def fit_curvature(points: FloatArray) -> tuple[float, FloatArray]:
    """Curvature (1/m) of tip points, and the normal of their plane.

    Best-fit plane (SVD), then the algebraic (Kåsa) circle fit in it. Straight points give
    κ ≈ 0.
    """
    pts = np.asarray(points, dtype=float)
    if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) < 3 or not np.all(np.isfinite(pts)):
        raise InputError("curvature fit needs at least 3 finite 3-D points")
    centre = pts.mean(axis=0)
    _, _, vt = np.linalg.svd(pts - centre)
    e1, e2, normal = vt[0], vt[1], vt[2]
    uv = np.stack([(pts - centre) @ e1, (pts - centre) @ e2], axis=1)
    # x² + y² + D x + E y + F = 0, least squares.
    A = np.column_stack([uv, np.ones(len(uv))])
    rhs = -(uv**2).sum(axis=1)
    sol, *_ = np.linalg.lstsq(A, rhs, rcond=None)
    D, E, F = sol
    r2 = D**2 / 4 + E**2 / 4 - F
    if r2 <= 0 or not math.isfinite(r2):
        return 0.0, normal
    return 1.0 / math.sqrt(r2), normal
