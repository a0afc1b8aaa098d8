"""The needle's devices as plain objects.

The 2-axis actuation unit (insertion stage and rotation motor) with its limits, and the
simulated magnetic tracker. The ``needle_actuator`` and ``magnetic_tracker`` nodes wrap
them; the experiment mode steps them directly.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from pliant_core.errors import ConfigError, InputError

FloatArray = NDArray[np.float64]


# A speed command up to this many times an axis' limit is clamped to the limit; beyond it,
# refused (no controller asks for that: it is a bug or garbage, e.g. ±1e300).
SANITY_FACTOR = 10.0


@dataclass(frozen=True)
class ActuatorLimits:
    """The actuation unit's limits, enforced whatever drives it."""

    travel: float = 0.2                 # m, insertion stage travel from its home (0)
    max_speed: float = 0.01             # m/s, insertion
    max_accel: float = 0.05             # m/s², insertion
    max_rotation_speed: float = 2 * math.pi   # rad/s
    max_rotation_accel: float = 60.0    # rad/s²
    command_timeout_s: float = 0.3      # s without a command → decelerate to rest

    def __post_init__(self) -> None:
        for name in ("travel", "max_speed", "max_accel", "max_rotation_speed", "max_rotation_accel",
                     "command_timeout_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ConfigError(f"actuator {name} must be > 0, got {v!r}")


class Actuator:
    """Velocity-commanded insertion and rotation axes.

    Every limit is enforced here, whatever drives the hardware (safe by default: at rest
    until enabled by a valid command).
    """

    def __init__(self, limits: ActuatorLimits | None = None) -> None:
        self.lim = limits or ActuatorLimits()
        self.position = 0.0          # m, insertion
        self.angle = 0.0             # rad, rotation
        self.speed = 0.0             # m/s
        self.rotation_speed = 0.0    # rad/s
        self.command = (0.0, 0.0)
        self.last_command_t = -math.inf
        self.estopped = False
        self.clamped = 0
        self.rejected = 0
        self.status = "idle"

    def set_command(self, u1: float, u2: float, t: float) -> None:
        """Velocity command (m/s, rad/s) at time t.

        Within ``SANITY_FACTOR`` times an axis' speed limit it is clamped to the limit (a
        controller's saturation); NaN, infinite or beyond that bound it is no command but
        garbage: InputError, and the axes stop.
        """
        lim = self.lim
        if not (math.isfinite(u1) and math.isfinite(u2)):
            self.rejected += 1
            self.command = (0.0, 0.0)
            raise InputError(f"actuator command must be finite, got insertion {u1!r} m/s, rotation {u2!r} rad/s")
        if abs(u1) > SANITY_FACTOR * lim.max_speed or abs(u2) > SANITY_FACTOR * lim.max_rotation_speed:
            self.rejected += 1
            self.command = (0.0, 0.0)
            raise InputError(f"actuator command beyond {SANITY_FACTOR:g}x the speed limits (insertion |u| <= "
                             f"{SANITY_FACTOR * lim.max_speed:g} m/s, rotation |w| <= "
                             f"{SANITY_FACTOR * lim.max_rotation_speed:.4g} rad/s), got {u1!r} m/s, {u2!r} rad/s: "
                             "refused, axes stopped")
        if self.estopped:
            self.rejected += 1
            raise InputError("actuator is e-stopped: commands are refused until reset")
        c1 = max(-lim.max_speed, min(lim.max_speed, u1))
        c2 = max(-lim.max_rotation_speed, min(lim.max_rotation_speed, u2))
        if (c1, c2) != (u1, u2):
            self.clamped += 1
        self.command = (c1, c2)
        self.last_command_t = t

    def estop(self) -> None:
        """Stop both axes now and latch: no command moves them until :meth:`reset_estop`."""
        self.estopped = True
        self.command = (0.0, 0.0)
        self.speed = self.rotation_speed = 0.0
        self.status = "e-stopped"

    def reset_estop(self) -> None:
        """Release the e-stop latch; the axes stay at rest until the next command."""
        self.estopped = False
        self.status = "idle"

    def step(self, dt: float, t: float) -> tuple[float, float]:
        """Advance dt s; returns the mean (insertion, rotation) speeds over the step."""
        lim = self.lim
        want1, want2 = self.command
        if self.estopped:
            want1 = want2 = 0.0
        elif t - self.last_command_t > lim.command_timeout_s:
            want1 = want2 = 0.0
            self.status = "timeout" if math.isfinite(self.last_command_t) else "idle"
        else:
            self.status = "moving" if (want1 or want2) else "holding"
        v0, w0 = self.speed, self.rotation_speed
        v1 = v0 + max(-lim.max_accel * dt, min(lim.max_accel * dt, want1 - v0))
        w1 = w0 + max(-lim.max_rotation_accel * dt, min(lim.max_rotation_accel * dt, want2 - w0))
        mean_v = 0.5 * (v0 + v1)
        new_pos = self.position + mean_v * dt
        if new_pos > lim.travel or new_pos < 0.0:  # travel limit: stop there
            new_pos = min(max(new_pos, 0.0), lim.travel)
            mean_v = (new_pos - self.position) / dt
            v1 = 0.0
            self.status = "travel limit"
        self.position, self.speed = new_pos, v1
        mean_w = 0.5 * (w0 + w1)
        self.angle += mean_w * dt
        self.rotation_speed = w1
        return mean_v, mean_w


def mean_dropout_length(mean_samples: float) -> float:
    """Mean length of a drop-out burst, samples.

    That of max(1, round(X)) for X exponential with mean ``mean_samples`` (a burst is at
    least one sample).
    """
    if not mean_samples >= 1:
        raise ConfigError(f"dropout_mean_samples must be >= 1, got {mean_samples!r}")
    k = np.arange(1, int(60 * mean_samples) + 2)
    lo, hi = np.exp(-(k - 0.5) / mean_samples), np.exp(-(k + 0.5) / mean_samples)
    return float(1.0 - math.exp(-0.5 / mean_samples) + np.sum(k * (lo - hi)))


def dropout_start_probability(lost_fraction: float, mean_samples: float) -> float:
    """The chance per visible sample that a burst starts, for a long-run lost fraction f.

    A cycle is a geometric run of visible samples (mean (1 − p)/p) then a burst (mean
    L), so f = L / (L + (1 − p)/p), p = f / (f + L (1 − f)).
    """
    if not 0.0 <= lost_fraction < 1.0:
        raise ConfigError(f"dropout_fraction must be in [0, 1), got {lost_fraction!r}")
    L = mean_dropout_length(mean_samples)
    return lost_fraction / (lost_fraction + L * (1.0 - lost_fraction))


def dropout_lost_fraction(start_probability: float, mean_samples: float) -> float:
    """The long-run fraction of samples a burst-start chance p loses (the inverse of the above)."""
    if start_probability <= 0.0:
        return 0.0
    L = mean_dropout_length(mean_samples)
    return L / (L + (1.0 - start_probability) / start_probability)


def new_sample_instant(last_t: float | None, t: float, rate_hz: float) -> bool:
    """Whether a tracker timer firing on the truth stamped ``t`` (s) takes a sample.

    ``last_t`` is the stamp of the last one taken. A sim-time timer can fire twice on one clock step, and two
    noisy samples of one instant would be counted twice by the filter — but the truth comes on
    its own grid (the actuator's 10 ms steps), so a 40 Hz timer finds it 20 and 30 ms apart in
    turn. Half a period apart is a new instant; "a whole period" (the rule before) kept every
    other sample, 20 Hz, and the EKF predicted through the gaps.
    """
    return last_t is None or t - last_t >= 0.5 / rate_hz


@dataclass(frozen=True)
class TrackerConfig:
    """The simulated tracker's noise, drop-outs and measurement volume."""

    sigma: float = 0.5e-3               # m, position noise per axis
    angle_sigma: float = 0.005          # rad, orientation noise
    dropout_probability: float = 0.02   # chance that a drop-out starts at a sample
    dropout_mean_samples: float = 4.0   # mean drop-out length, samples
    volume_min: tuple[float, float, float] = (-0.25, -0.25, -0.1)   # m, measurement volume
    volume_max: tuple[float, float, float] = (0.25, 0.25, 0.4)

    def __post_init__(self) -> None:
        if not (self.sigma >= 0 and self.angle_sigma >= 0 and 0 <= self.dropout_probability < 1
                and self.dropout_mean_samples >= 1):
            raise ConfigError("tracker: sigma, angle_sigma >= 0, dropout_probability in [0, 1), "
                              "dropout_mean_samples >= 1")


@dataclass(frozen=True)
class TrackerSample:
    """One tracker sample: the tool's pose when visible, and why not when not."""

    position: FloatArray        # m (NaN when not visible)
    rotation: FloatArray        # 3 × 3 (NaN when not visible)
    visible: bool
    quality: float              # RMS-like error estimate, m (NaN when not visible)
    frame: int
    reason: str = ""            # "dropout" | "out_of_volume" when not visible


class TrackerSim:
    """Samples a true pose with Gaussian noise, bursts of drop-outs and a measurement volume."""

    def __init__(self, config: TrackerConfig, rng: np.random.Generator) -> None:
        self.cfg, self.rng = config, rng
        self.frame = 0
        self.drop_left = 0
        self.dropped = 0  # samples lost to drop-outs (``dropped / frame``: the realised fraction)

    def sample(self, g: FloatArray) -> TrackerSample:
        """A noisy sample of the true tip pose ``g`` (4 × 4), or a drop-out."""
        c = self.cfg
        self.frame += 1
        nan3 = np.full(3, np.nan)
        p = g[:3, 3]
        if np.any(p < np.asarray(c.volume_min)) or np.any(p > np.asarray(c.volume_max)):
            return TrackerSample(nan3, np.full((3, 3), np.nan), False, math.nan, self.frame, "out_of_volume")
        if self.drop_left == 0 and self.rng.random() < c.dropout_probability:
            self.drop_left = max(1, round(self.rng.exponential(c.dropout_mean_samples)))
        if self.drop_left > 0:
            self.drop_left -= 1
            self.dropped += 1
            return TrackerSample(nan3, np.full((3, 3), np.nan), False, math.nan, self.frame, "dropout")
        noisy = p + self.rng.normal(scale=c.sigma, size=3) if c.sigma > 0 else p.copy()
        w = self.rng.normal(scale=c.angle_sigma, size=3) if c.angle_sigma > 0 else np.zeros(3)
        th = float(np.linalg.norm(w))
        K = np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])
        dR = np.eye(3) + (math.sin(th) / th * K + (1 - math.cos(th)) / th**2 * K @ K if th > 0 else 0)
        return TrackerSample(noisy, g[:3, :3] @ dR, True, c.sigma * math.sqrt(3), self.frame)
