"""Continuous-discrete EKF of the needle tip, on the pose itself (error state).

The tip pose g = (R, p) ∈ SE(3) moves as ġ = g (V̂₁ u₁ + V̂₂ u₂) with known inputs u = (u₁
insertion m/s, u₂ rotation rad/s) (see :mod:`~pliant_core.needle.kinematics`). The filter keeps a
nominal pose ĝ and the covariance P of the 6-vector error ξ = (δp, δθ) in world axes:
p = p̂ + δp, R = exp([δθ]×) R̂ — a position error in m and a rotation vector in rad. No angle
coordinates enter the filter, so it has no singularity (Euler angles α, β, γ — R = R_x(α)
R_y(β) R_z(γ) — lock at β = ±π/2; :attr:`NeedleEKF.q` gives them for display only).

Prediction over a step with constant inputs is exact for ĝ (the SE(3) exponential), and the
error moves as δp' = δp − [Δp̂]× δθ, δθ' = δθ (Δp̂ the nominal displacement in the step: the
same motion turned by the rotation error), so P' = Φ P Φᵀ + Q_c h per sub-step of at most
``max_substep`` s, Φ = [[I, −[Δp̂]×], [0, I]], Q_c = diag(q_position² I, q_angle² I) white noise
standing for the model's errors (its curvature, tissue). A tracker position z = p + v,
v ~ N(0, σ² I), updates the error (H = [I 0]) in Joseph form (filterpy's
ExtendedKalmanFilter), which is then folded into ĝ and reset to zero. A measurement whose
squared Mahalanobis distance (NIS) exceeds the χ²(3) quantile ``gate_probability`` is
rejected; during drop-outs the filter only predicts. After every step the covariance is
guarded: symmetrised, and when it is not positive definite or its diagonal leaves [``p_min``,
``p_max``] its eigenvalues are clipped to that range.

Track: a filter started (or restarted) away from the tip gates out every measurement, and
predicting on inputs alone it would steer blind. After ``reacquire_after`` consecutive
rejections it re-initialises on the measurement (position = z, position std
``reacquire_position_std``; angles from a hint — see :func:`reacquire_hint` — with std
``reacquire_angle_std``). It is ``confirmed`` — its estimate fit to act on — only after
``confirm_after`` consecutive accepted measurements since its start or last re-initialisation
(and stays so until the next re-initialisation).

Noise adaptation (``adaptive_noise``): a lab rarely knows its tracker's noise in tissue (an EM
tracker degrades near metal), and a filter that assumes too little is overconfident and gates
out genuine poses. With the option on, the per-axis variance σ̂² is estimated from the
innovations by covariance matching: E[y yᵀ] = H P⁻ Hᵀ + R, so each measurement gives the sample
s = (yᵀy − tr(H P⁻ Hᵀ)) / 3, and σ̂² follows them with an exponential forgetting of time
constant ``noise_time_constant_s`` (weight (1 − exp(−Δt/τ)) w², Δt the time since the last sample,
at most τ/5), clipped to [``sigma_min``², ``sigma_max``²]. w = σ̂² / (σ̂² + tr(H P⁻ Hᵀ)/3) is the
noise's share of the innovation's variance: a variance estimated from one sample is worth less
the more other variance the sample holds (its information falls with that variance squared), so
a sample taken while the filter itself is unsure (a start or re-initialisation: P ≫ R, the
sample near −tr(H P⁻ Hᵀ)/3) teaches almost nothing instead of pushing σ̂² to its floor.
R = σ̂² I then gates and fuses the next measurement. Outliers are kept out: a measurement
implausible even under the largest noise allowed (its NIS with R = ``sigma_max``² I beyond the
gate) teaches nothing, and one sample may raise σ̂² by a bounded factor (s is capped at the
gate / 3 × σ̂²). ``sigma`` is the start value.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from filterpy.kalman import ExtendedKalmanFilter
from numpy.typing import NDArray
from scipy.stats import chi2

from pliant_core.errors import ConfigError, InputError
from pliant_core.needle.kinematics import pose_from_q, q_from_pose, rotation, skew, so3_exp, so3_log, step_pose

FloatArray = NDArray[np.float64]
H = np.hstack([np.eye(3), np.zeros((3, 3))])


@dataclass(frozen=True)
class EkfConfig:
    """The filter's model, noise, gate and re-acquisition settings."""

    kappa: float = 1.0 / 0.15            # 1/m, the model's curvature
    sigma: float = 0.5e-3                # m, tracker position noise (per axis)
    q_position: float = 3e-5             # m/√s, process noise of the position (per axis)
    q_angle: float = 0.003               # rad/√s, process noise of the orientation (per axis)
    gate_probability: float = 0.9999     # χ²(3) gate on the NIS
    max_substep: float = 0.025           # s, sub-step of the covariance prediction
    p_min: float = 1e-14                 # covariance eigenvalue floor
    p_max: float = 10.0                  # covariance eigenvalue cap (m², rad²)
    reacquire_after: int = 10            # consecutive rejections → re-initialise on the measurement
    confirm_after: int = 5               # consecutive acceptances before the estimate is confirmed
    reacquire_position_std: float = 2e-3   # m, position std after a re-initialisation
    reacquire_angle_std: float = 0.1     # rad, angle std after a re-initialisation
    adaptive_noise: bool = True          # estimate the tracker noise σ from the innovations
    noise_time_constant_s: float = 0.5   # s, forgetting of the noise estimate
    sigma_min: float = 0.05e-3           # m, lower bound of the noise estimate
    sigma_max: float = 3e-3              # m, upper bound of the noise estimate (and of what it learns from)

    def __post_init__(self) -> None:
        for name in ("sigma", "q_position", "q_angle", "max_substep", "p_min", "p_max"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ConfigError(f"EKF {name} must be > 0, got {v!r}")
        if not (math.isfinite(self.kappa) and self.kappa >= 0):
            raise ConfigError(f"EKF kappa must be >= 0 1/m, got {self.kappa!r}")
        if not 0.5 < self.gate_probability < 1.0:
            raise ConfigError(f"EKF gate_probability must be in (0.5, 1), got {self.gate_probability!r}")
        if self.p_min >= self.p_max:
            raise ConfigError("EKF p_min must be < p_max")
        for name in ("reacquire_after", "confirm_after"):
            v = getattr(self, name)
            if not (isinstance(v, int) and v >= 1):
                raise ConfigError(f"EKF {name} must be an integer >= 1, got {v!r}")
        for name in ("noise_time_constant_s", "sigma_min", "sigma_max"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ConfigError(f"EKF {name} must be > 0, got {v!r}")
        if self.adaptive_noise and not self.sigma_min <= self.sigma <= self.sigma_max:
            raise ConfigError(f"EKF sigma {self.sigma!r} m must lie in [sigma_min, sigma_max] = "
                              f"[{self.sigma_min!r}, {self.sigma_max!r}] m when the noise is adapted")
        for name in ("reacquire_position_std", "reacquire_angle_std"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ConfigError(f"EKF {name} must be > 0, got {v!r}")


@dataclass(frozen=True)
class Update:
    """What one measurement did: accepted or gated out, its NIS, a re-initialisation."""

    accepted: bool
    nis: float
    reinitialized: bool = False


def reacquire_hint(entry: FloatArray, z: FloatArray, rotation: float | None, min_chord: float = 5e-3) -> FloatArray:
    """Angles (α, β, γ) for a filter re-initialised at measured tip position ``z``.

    The heading is along the chord from the entry pose's position to z (a needle steered to a
    target keeps close to its line of sight; the entry heading for a chord shorter than
    ``min_chord``), and γ = the entry's γ plus the stage's rotation since the start
    (``rotation``, rad; the entry's γ when unknown).
    """
    q_entry = q_from_pose(np.asarray(entry, dtype=float))
    d = np.asarray(z, dtype=float) - q_entry[:3]
    alpha, beta = q_entry[3], q_entry[4]
    n = float(np.linalg.norm(d))
    if n >= min_chord:
        d = d / n
        beta = math.asin(max(-1.0, min(1.0, float(d[0]))))
        alpha = math.atan2(-float(d[1]), float(d[2]))
    gamma = q_entry[5] + (rotation if rotation is not None and math.isfinite(rotation) else 0.0)
    gamma = (gamma + math.pi) % (2 * math.pi) - math.pi
    return np.array([alpha, beta, gamma])


class NeedleEKF:
    """The continuous-discrete EKF of the tip pose.

    ``q0`` = (x, y, z, α, β, γ) of the initial pose (or ``g0``, a 4 × 4 pose), ``P0`` the
    covariance of its error (δp, δθ) in world axes.
    """

    def __init__(self, q0: FloatArray | None, P0: FloatArray, config: EkfConfig | None = None, *,
                 g0: FloatArray | None = None) -> None:
        self.cfg = config or EkfConfig()
        if g0 is not None:
            g0 = np.asarray(g0, dtype=float)
            if g0.shape != (4, 4) or not np.all(np.isfinite(g0)):
                raise ConfigError(f"EKF initial pose must be a finite 4 × 4 matrix, got shape {g0.shape}")
            g = g0.copy()
        else:
            q0 = np.asarray(q0, dtype=float)
            if q0.shape != (6,) or not np.all(np.isfinite(q0)):
                raise ConfigError(f"EKF initial state must be 6 finite numbers, got shape {q0.shape}")
            g = pose_from_q(q0)
        P0 = np.asarray(P0, dtype=float)
        if P0.shape != (6, 6) or not np.all(np.isfinite(P0)):
            raise ConfigError(f"EKF initial covariance must be 6 × 6 and finite, got shape {P0.shape}")
        self._g = g
        self.kf = ExtendedKalmanFilter(dim_x=6, dim_z=3)
        self.kf.x = np.zeros((6, 1))  # the error state: zero between updates
        self.kf.P = self._guard(P0)
        self.kf.R = np.eye(3) * self.cfg.sigma**2
        self.Qc = np.diag([self.cfg.q_position**2] * 3 + [self.cfg.q_angle**2] * 3)
        self.gate = float(chi2.ppf(self.cfg.gate_probability, 3))
        self.rejected = 0
        self.accepted = 0
        self.reinitialized = 0
        self.reject_streak = 0
        self.accept_streak = 0
        self._confirmed = False
        self.last_nis = math.nan
        self._noise_dt = 0.0                     # s predicted since the noise estimate last learned
        self.noise_samples = 0                   # measurements the noise estimate learned from

    @property
    def g(self) -> FloatArray:
        """The estimated tip pose (4 × 4)."""
        return self._g.copy()

    @property
    def q(self) -> FloatArray:
        """(x, y, z, α, β, γ) of the estimate, for display (the angles are singular at β = ±π/2)."""
        return q_from_pose(self._g)

    @property
    def P(self) -> FloatArray:
        """Covariance of the error (δp m, δθ rad) in world axes.

        The convention of ROS's PoseWithCovariance: position, then rotations about the fixed
        x, y, z axes.
        """
        return np.asarray(self.kf.P)

    @property
    def sigma(self) -> float:
        """The tracker noise per axis the filter uses now, m (``sigma``, or its estimate)."""
        return math.sqrt(float(self.kf.R[0, 0]))

    def _guard(self, P: FloatArray) -> FloatArray:
        P = 0.5 * (P + P.T)
        d = np.diag(P)
        if d.min() > self.cfg.p_min and d.max() < self.cfg.p_max:
            try:  # the usual case, cheaply: positive definite and within bounds on the diagonal
                L = np.linalg.cholesky(P)
                if np.diag(L).min() ** 2 >= self.cfg.p_min:
                    return P
            except np.linalg.LinAlgError:
                pass
        w, V = np.linalg.eigh(P)
        if w.min() >= self.cfg.p_min and w.max() <= self.cfg.p_max:
            return P
        w = np.clip(w, self.cfg.p_min, self.cfg.p_max)
        return np.asarray((V * w) @ V.T)

    def predict(self, dt: float, u1: float, u2: float) -> None:
        """Move the estimate over ``dt`` s with constant inputs (exact for the pose)."""
        if not (math.isfinite(dt) and dt >= 0 and math.isfinite(u1) and math.isfinite(u2)):
            raise InputError(f"EKF predict: dt {dt!r} must be >= 0 and inputs finite ({u1!r}, {u2!r})")
        if dt == 0:
            return
        self._noise_dt += dt
        n = max(1, math.ceil(dt / self.cfg.max_substep))
        h = dt / n
        g, P = self._g, self.P.copy()
        Phi = np.eye(6)
        Qh = self.Qc * h
        for _ in range(n):
            g_next = step_pose(g, u1, u2, self.cfg.kappa, h)
            Phi[:3, 3:] = -skew(g_next[:3, 3] - g[:3, 3])
            P = Phi @ P @ Phi.T + Qh
            g = g_next
        self._g = np.asarray(g)
        self.kf.P = self._guard(P)

    def innovation(self, z: FloatArray) -> tuple[FloatArray, FloatArray, float]:
        """(innovation y, its covariance S, NIS) of a position measurement."""
        y = np.asarray(z, dtype=float) - self._g[:3, 3]
        S = self.P[:3, :3] + self.kf.R
        return y, S, float(y @ np.linalg.solve(S, y))

    @property
    def confirmed(self) -> bool:
        """``confirm_after`` measurements in a row agreed with the filter since its (re)start.

        An outlier later does not undo it; a re-initialisation does.
        """
        return self._confirmed

    def update(self, z: FloatArray, angles_hint: FloatArray | None = None) -> Update:
        """Gate and fuse a position measurement.

        The ``reacquire_after``-th rejection in a row re-initialises the filter on ``z``
        (angles from ``angles_hint``, else kept).
        """
        z = np.asarray(z, dtype=float).reshape(-1)
        if z.shape != (3,) or not np.all(np.isfinite(z)):
            raise InputError(f"EKF update: a measurement is 3 finite positions (m), got {z!r}")
        y, _, nis = self.innovation(z)
        self.last_nis = nis
        if self.cfg.adaptive_noise:
            self._learn_noise(y)
        if nis > self.gate:
            self.rejected += 1
            self.accept_streak = 0
            self.reject_streak += 1
            if self.reject_streak < self.cfg.reacquire_after:
                return Update(False, nis)
            self.reinitialize(z, angles_hint)
            return Update(False, nis, reinitialized=True)
        p_hat = self._g[:3, 3].copy()
        self.kf.x = np.zeros((6, 1))
        self.kf.update(z.reshape(3, 1), lambda _x: H, lambda x: (p_hat + x[:3, 0]).reshape(3, 1))
        self._inject(np.asarray(self.kf.x[:, 0]))
        self.kf.P = self._guard(np.asarray(self.kf.P))
        self.accepted += 1
        self.reject_streak = 0
        self.accept_streak += 1
        self._confirmed = self._confirmed or self.accept_streak >= self.cfg.confirm_after
        return Update(True, nis)

    def _learn_noise(self, y: FloatArray) -> None:
        """Covariance matching on the innovation ``y`` (before its update; see the module text)."""
        c = self.cfg
        hph = self.P[:3, :3]
        if float(y @ np.linalg.solve(hph + np.eye(3) * c.sigma_max**2, y)) > self.gate:
            return  # an outlier even for the noisiest tracker allowed
        var = float(self.kf.R[0, 0])
        prior = float(np.trace(hph)) / 3.0
        sample = min(float(y @ y) / 3.0 - prior, self.gate / 3.0 * var)
        dt = min(self._noise_dt, c.noise_time_constant_s / 5.0)
        self._noise_dt = 0.0
        # The sample is worth (noise share of the innovation variance)²: with P ≫ R, as after a
        # re-initialisation, it is mostly −tr(HPHᵀ)/3 and, unweighted, drove σ̂ to its floor.
        share = var / (var + prior)
        a = (1.0 - math.exp(-dt / c.noise_time_constant_s)) * share * share
        var = min(max((1.0 - a) * var + a * sample, c.sigma_min**2), c.sigma_max**2)
        self.kf.R = np.eye(3) * var
        self.noise_samples += 1

    def _inject(self, xi: FloatArray) -> None:
        """Fold the error estimate ξ = (δp, δθ) into the nominal pose; the error is zero again."""
        g = self._g.copy()
        g[:3, 3] = g[:3, 3] + xi[:3]
        g[:3, :3] = so3_exp(xi[3:]) @ g[:3, :3]
        self._g = g
        self.kf.x = np.zeros((6, 1))

    def reinitialize(self, z: FloatArray, angles: FloatArray | None = None) -> None:
        """Restart on measured position ``z`` with the re-acquisition uncertainty; unconfirmed.

        The orientation is R_x(α) R_y(β) R_z(γ) of ``angles``, else kept.
        """
        c = self.cfg
        g = self._g.copy()
        g[:3, 3] = np.asarray(z, dtype=float).reshape(3)
        if angles is not None:
            a = np.asarray(angles, dtype=float).reshape(3)
            g[:3, :3] = rotation(float(a[0]), float(a[1]), float(a[2]))
        self._g = g
        self.kf.x = np.zeros((6, 1))
        self.kf.P = self._guard(np.diag([c.reacquire_position_std**2] * 3 + [c.reacquire_angle_std**2] * 3))
        self.reinitialized += 1
        self.reject_streak = self.accept_streak = 0
        self._confirmed = False


def pose_error(g_true: FloatArray, g_est: FloatArray) -> FloatArray:
    """The error ξ = (δp, δθ) of an estimate in the filter's convention.

    p_true = p_est + δp, R_true = exp([δθ]×) R_est (world axes).
    """
    g_true, g_est = np.asarray(g_true, dtype=float), np.asarray(g_est, dtype=float)
    return np.concatenate([g_true[:3, 3] - g_est[:3, 3], so3_log(g_true[:3, :3] @ g_est[:3, :3].T)])


def nees(g_true: FloatArray, g_est: FloatArray, P: FloatArray) -> float:
    """Normalised estimation error squared ξᵀ P⁻¹ ξ of a pose estimate (6 degrees of freedom)."""
    e = pose_error(g_true, g_est)
    return float(e @ np.linalg.solve(P, e))
