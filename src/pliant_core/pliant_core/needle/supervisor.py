"""What the needle controller decides around the steering law.

Shared by the ``needle_controller`` node and the experiment mode.

:class:`NeedleSupervisor` takes the estimates, the target and the stage's joint states as they
arrive (each with its stamp) and, on each control tick, gives the speeds to command and why:

- **Waiting** for a target and an estimate: zero speeds.
- **Start delay**: zero speeds for ``start_delay_s`` after both are first there.
- **Stale estimate**: zero speeds while the estimate is older than ``stale_timeout_s``. Its
  age is measured against the newest joint state's stamp (the actuator's time) when joint
  states come, else against the caller's clock. A loaded process queues data behind its
  clock, so judged by the clock a fresh estimate looked stale.
- **Steering**: the estimate is carried forward over the stage's motion since its capture
  (:class:`~pliant_core.needle.control.StageHistory`). The law stops earlier by the travel
  during the joint states' lag behind the clock. A bad state (InputError) commands nothing.
- **Stopped** (reached, unreachable, maximum insertion): latched; zero speeds from then on.
  The run is reported once the stage is at rest (:attr:`Decision.report`).

Inputs out of order are refused with a message, not applied. An estimate more than
``REORDER_S`` behind the newest is refused. A later one stamped earlier is still taken: a
measurement update may follow a drop-out prediction stamped later, and it is the better
estimate. Joint states older than the newest are refused.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from pliant_core.errors import InputError
from pliant_core.needle.control import NeedleSteering, StageHistory, target_problem
from pliant_core.pacing import LoopLatency
from pliant_core.params import Values

FloatArray = NDArray[np.float64]
REORDER_S = 1.0  # an estimate this far behind the newest one is refused


@dataclass(frozen=True)
class Decision:
    """One tick's outcome.

    ``state``: ``moving``, ``waiting``, ``delay``, ``stale``, ``error``,
    ``stop`` (this tick stopped the insertion: ``stop`` names why) or ``stopped`` (latched).
    ``message`` says why the needle does not move, where there is something to say.
    """

    u1: float = 0.0
    u2: float = 0.0
    state: str = "moving"
    message: str = ""
    stop: str = ""
    report: bool = False  # stopped, the stage at rest, not reported yet: report the run now


class NeedleSupervisor:
    """The stop / arm / stale logic around :class:`NeedleSteering` (see the module text)."""

    def __init__(self, steer: NeedleSteering, params: Values) -> None:
        self.steer = steer
        self.curvature = params.curvature
        self.stale_timeout_s = params.stale_timeout_s
        self.start_delay_s = params.start_delay_s
        self.g: FloatArray | None = None
        self.t_est = 0.0
        self.target: FloatArray | None = None
        self.insertion: float | None = None
        self.last_insertion: float | None = None
        self.t_joint: float | None = None  # stamp of the newest joint state, s
        self.speed = 0.0
        self.stage = StageHistory()
        self.armed_at: float | None = None
        self.stopped: tuple[str, str] | None = None
        self.reported = False
        self.latency: deque[float] = deque(maxlen=100_000)  # capture → the command answering it, s
        self.t_answered = -1.0  # capture stamp of the estimate the last counted command answered

    def on_estimate(self, t: float, g: FloatArray) -> str | None:
        """Take the tip estimate ``g`` (4×4) captured at ``t``; a refusal's reason, else None."""
        if t < self.t_est - REORDER_S:
            return f"ignored estimate stamped {t:.3f} s: {self.t_est - t:.3f} s behind the newest one"
        self.g, self.t_est = np.asarray(g, dtype=float), float(t)
        return None

    def on_target(self, p: FloatArray | Sequence[float]) -> str | None:
        """Take the target position (m); the problem with it, else None (it is then kept)."""
        x = np.asarray(p, dtype=float)
        problem = target_problem(x)
        if problem is not None:
            return f"{problem}: ignored, the needle does not move on it"
        self.target = x
        return None

    def on_joints(self, t: float, speed: float, position: tuple[float, float] | None) -> str | None:
        """Take a joint state: insertion speed (m/s) and, when given, (insertion m, angle rad)."""
        if self.t_joint is not None and t <= self.t_joint:
            if t < self.t_joint:  # out of order: the stage's newest state is what the law acts on
                return f"ignored joint state stamped {t:.3f} s: older than {self.t_joint:.3f} s"
            return None  # the same state again
        self.speed = float(speed)
        if t > 0:
            self.t_joint = float(t)
        if position is not None:
            self.insertion = float(position[0])
            self.stage.add(t, float(position[0]), float(position[1]))
        return None

    def tick(self, now: float) -> Decision:
        """The speeds to command at clock time ``now`` (s), and why."""
        if self.stopped is not None:
            report = not self.reported and abs(self.speed) < 1e-9
            self.reported = self.reported or report
            return Decision(state="stopped", stop=self.stopped[0], message=self.stopped[1], report=report)
        if self.target is None or self.g is None:
            return Decision(state="waiting")
        if self.armed_at is None:
            self.armed_at = now
        if now - self.armed_at < self.start_delay_s:
            return Decision(state="delay")
        age = (self.t_joint if self.t_joint is not None else now) - self.t_est
        if age > self.stale_timeout_s:
            return Decision(state="stale", message=f"tip estimate is {age:.2f} s old: needle stopped")
        ds = 0.0
        if self.insertion is not None:
            ds = self.insertion - self.last_insertion if self.last_insertion is not None else 0.0
            self.last_insertion = self.insertion
        try:
            g_now = self.stage.propagate(self.g, self.t_est, self.curvature)
            # Joint states queued behind this tick (a loaded process) mean the stage is already
            # further on: stop that much earlier.
            lag = max(0.0, now - self.t_joint) if self.t_joint is not None else 0.0
            cmd = self.steer.update(g_now, self.target, ds, lead=abs(self.speed) * min(lag, 1.0))
        except InputError as exc:
            return Decision(state="error", message=f"no motion: {exc}")
        if cmd.stop:
            self.stopped = (cmd.stop, cmd.message)
            return Decision(state="stop", stop=cmd.stop, message=cmd.message)
        if self.t_est != self.t_answered:  # the first command acting on this estimate answers it
            self.t_answered = self.t_est
            self.latency.append(max(0.0, now - self.t_est))
        return Decision(u1=cmd.u1, u2=cmd.u2)

    def metrics(self) -> dict[str, float]:
        """The run's numbers (finite ones): estimated final error, saturations, reached, loop latency."""
        est = (float(np.linalg.norm(self.g[:3, 3] - self.target)) if self.g is not None and self.target is not None
               else math.nan)
        reason = self.stopped[0] if self.stopped is not None else ""
        out = {"controller_estimated_error_m": est, "rotation_saturations": float(self.steer.saturations),
               "reached": 1.0 if reason == "reached" else 0.0}
        lat = LoopLatency.percentiles(self.latency)
        if lat["n"]:
            out.update({"loop_latency_p50_s": lat["p50_s"], "loop_latency_p99_s": lat["p99_s"],
                        "loop_latency_max_s": lat["max_s"]})
        return {k: v for k, v in out.items() if math.isfinite(v)}
