"""How far a simulator may advance on each of its timer ticks (shared by both simulators).

Free running, sim time follows wall time × ``real_time_factor``; a stalled process does not
integrate a long stretch on one stale command (it would open a closed loop): past
``max_steps`` per tick sim time slows down instead of racing to catch up.

In lockstep (``lockstep_max_lag_s`` > 0) sim time also never runs more than that far ahead of
the newest command of any command source it has heard from. A command's stamp is the sim time
it answers (a finger command: the capture time of the finger state it was computed from; a
needle command: the controller's clock), so the lag is that loop's latency in sim time. On a
loaded machine the run then slows down instead of the loop seeing seconds of delay; on an
idle one nothing changes. A source silent for
``lockstep_release_s`` of wall time is no longer waited for (a controller that stopped on
purpose must not freeze the simulation) until it sends again. Real hardware cannot wait:
lockstep is a simulator feature only (the nodes ignore it, and say so, with a real backend or
without /clock).
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Hashable, Iterable
from dataclasses import dataclass, field

from pliant_core.errors import ConfigError
from pliant_core.params import Param

PACING_PARAMS: dict[str, Param] = {
    "lockstep_max_lag_s": Param(0.0, "sim only: sim time waits while it is more than this ahead of the newest "
                                "command's stamp (the loop's latency); 0 = free running, s", 0.0, 10.0),
    "lockstep_release_s": Param(3.0, "sim only: a command source silent for this long (wall time) is no longer "
                                "waited for, s", 0.01, 600.0),
}


@dataclass
class Pacer:
    """Steps of ``dt`` a simulator may take now. Wall and sim times in seconds."""

    dt: float
    real_time_factor: float
    max_steps: int
    max_lag_s: float = 0.0
    release_s: float = 3.0
    wall_origin: float = 0.0
    sim_origin: float = 0.0
    waited_s: float = 0.0  # wall time spent held back by lockstep
    released: int = 0  # sources dropped after a silence
    _reported: int = 0  # of ``released``, how many take_released() has handed out
    _heard: dict[Hashable, tuple[float, float]] = field(default_factory=dict)  # source → (stamp, wall)
    _held_since: float | None = None

    def __post_init__(self) -> None:
        for name in ("dt", "real_time_factor", "release_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ConfigError(f"{name} must be a positive finite number, got {v!r}")
        if not (math.isfinite(self.max_lag_s) and self.max_lag_s >= 0):
            raise ConfigError(f"lockstep_max_lag_s must be ≥ 0, got {self.max_lag_s!r}")
        if self.max_steps < 1:
            raise ConfigError(f"max_steps must be ≥ 1, got {self.max_steps}")

    @property
    def lockstep(self) -> bool:
        """Sim time waits for the commands (``max_lag_s`` > 0)."""
        return self.max_lag_s > 0

    @property
    def held(self) -> bool:
        """The last :meth:`steps` was held back by lockstep."""
        return self._held_since is not None

    def anchor(self, wall: float, sim_t: float) -> None:
        """Sim time ``sim_t`` is now at wall time ``wall`` (start, resume, reset, a shortfall)."""
        self.wall_origin, self.sim_origin = wall, sim_t

    def heard(self, source: Hashable, stamp: float, wall: float) -> None:
        """A command from ``source`` computed from the measurement stamped ``stamp`` arrived."""
        self.heard_many((source,), stamp, wall)

    def heard_many(self, sources: Iterable[Hashable], stamp: float, wall: float) -> None:
        """:meth:`heard` for each of ``sources``: one command for many fingers.

        (36 calls of :meth:`heard` per command were a fifth of the simulator's time taking it.)
        """
        if not math.isfinite(stamp):
            return
        heard = self._heard
        for source in sources:
            old = heard.get(source)
            heard[source] = (stamp if old is None or stamp > old[0] else old[0], wall)

    def forget(self) -> None:
        """Drop every source (after a reset or when the fingers are re-placed)."""
        self._heard.clear()

    def take_released(self) -> int:
        """Sources dropped since the last call (for the node to log once)."""
        n, self._reported = self.released - self._reported, self.released
        return n

    def oldest_command(self, wall: float) -> float | None:
        """The oldest newest-stamp among live sources, or None when none is live."""
        live = [s for s, w in self._heard.values() if wall - w <= self.release_s]
        dropped = len(self._heard) - len(live)
        if dropped:
            self.released += dropped
            self._heard = {k: v for k, v in self._heard.items() if wall - v[1] <= self.release_s}
        return min(live) if live else None

    def steps(self, wall: float, sim_t: float) -> int:
        """How many steps to take now from sim time ``sim_t``; re-anchors when held back."""
        due = max(0, round((self.sim_origin + (wall - self.wall_origin) * self.real_time_factor - sim_t) / self.dt))
        n = min(due, self.max_steps)
        held = False
        if self.lockstep:
            oldest = self.oldest_command(wall)
            if oldest is not None:
                allowed = max(0, math.floor((oldest + self.max_lag_s - sim_t) / self.dt + 1e-9))
                held = allowed < n
                n = min(n, allowed)
        if held and self._held_since is None:
            self._held_since = wall
        elif not held and self._held_since is not None:
            self.waited_s += wall - self._held_since
            self._held_since = None
        if n < due:  # cannot keep up, or waiting: re-anchor rather than racing to catch up later
            self.anchor(wall, sim_t + n * self.dt)
        return n


@dataclass
class AnswerGate:
    """Which measurements a measurement-driven controller answers, by their own time.

    By capture stamps, seconds: on average at most one per ``period_s``, every one when
    they come at that rate or slower (jitter of up to a quarter period included), ``dt`` the
    time between the measurements answered. Each answer has a slot: a measurement is answered
    from half a period before the slot on, and the next slot is one period after this one or
    after this measurement, whichever is later — so answers are never closer than half a
    period, and never more than one per period in the long run. A repeated or older stamp is
    never answered. A gap longer than ``max_gap_periods`` periods (the measurements stopped: a
    restarted simulator or driver, a stalled link) is not a step to integrate over: that answer
    gets ``dt`` = one period, and ``gaps`` counts it (a controller integrated a 1.4 s outage in
    one step and pushed the shape 1.2 mm off).

    Why not a timer on the node clock: a simulator in lockstep holds its clock until the loop
    answers its newest state, and a clock-driven timer then never fires again — the loop
    stood still until the simulator's release (3 s), several times a run on a loaded host.
    """

    period_s: float
    last: float | None = None   # stamp of the last measurement answered
    slot: float = -math.inf     # the next answer's slot
    max_gap_periods: float = 10.0
    gaps: int = 0               # answers after a gap (dt replaced by one period)
    last_gap_s: float = 0.0     # the latest such gap, s

    def __post_init__(self) -> None:
        if not (math.isfinite(self.period_s) and self.period_s > 0):
            raise ConfigError(f"AnswerGate.period_s must be a finite number > 0, got {self.period_s!r}")

    def answer(self, t: float) -> float | None:
        """``dt`` to use if the measurement stamped ``t`` is to be answered, else None.

        An answered measurement becomes the last one answered.
        """
        if not math.isfinite(t) or (self.last is not None and t <= self.last):
            return None
        if t < self.slot - 0.5 * self.period_s:
            return None
        dt = t - self.last if self.last is not None else self.period_s
        if dt > self.max_gap_periods * self.period_s:
            self.gaps += 1
            self.last_gap_s, dt = dt, self.period_s
        self.last = t
        self.slot = max(self.slot + self.period_s, t + self.period_s)
        return dt


@dataclass
class LoopLatency:
    """Wall time from publishing a state to receiving the command that answers it.

    A simulator calls :meth:`sent` with each state's stamp when it publishes it, and
    :meth:`answered` with a command's stamp (the state it answers) when it arrives: the
    difference of the two wall times is the whole closed loop — DDS both ways, the
    controller's executor and its control law. The newest ``keep`` sent stamps are
    remembered (a command answering an older one is not counted: it is no latency sample of
    this window but the sign of a controller far behind, counted as ``unmatched``). Latencies
    collect until :meth:`take`, which returns their percentiles and starts a new window;
    :attr:`total` keeps every sample of the run.
    """

    keep: int = 500
    samples: list[float] = field(default_factory=list)
    total: deque[float] = field(default_factory=lambda: deque(maxlen=100_000))  # the run's newest
    unmatched: int = 0
    _sent: dict[float, float] = field(default_factory=dict)  # stamp → wall time published

    def sent(self, stamp: float, wall: float) -> None:
        """The state stamped ``stamp`` was published at wall time ``wall``."""
        if stamp in self._sent:
            return  # the same state again (paused, or a heartbeat while held): first publication counts
        self._sent[stamp] = wall
        if len(self._sent) > self.keep:
            del self._sent[next(iter(self._sent))]

    def answered(self, stamp: float, wall: float) -> float | None:
        """The latency of one command, s, or None when its state is not remembered."""
        t0 = self._sent.get(stamp)
        if t0 is None:
            self.unmatched += 1
            return None
        lat = max(0.0, wall - t0)
        self.samples.append(lat)
        self.total.append(lat)
        return lat

    @staticmethod
    def percentiles(values: Iterable[float]) -> dict[str, float]:
        """``p50_s``, ``p99_s``, ``max_s`` and ``n`` of ``values`` (NaN when empty)."""
        if not values:
            return {"p50_s": math.nan, "p99_s": math.nan, "max_s": math.nan, "n": 0.0}
        v = sorted(values)

        def at(q: float) -> float:  # nearest rank
            return v[min(len(v) - 1, math.ceil(q * len(v)) - 1)]

        return {"p50_s": at(0.50), "p99_s": at(0.99), "max_s": v[-1], "n": float(len(v))}

    def take(self) -> dict[str, float]:
        """Percentiles of the window since the last take; starts a new window."""
        out = self.percentiles(self.samples)
        self.samples = []
        return out


class ClockPeriod:
    """When periodic work of ``period_s`` is due on a clock that moves in steps.

    Sim time comes one /clock message at a time. Asked on each step, it answers at most once
    per step, on the first step at or past each due time; late steps skip the periods they
    missed (no burst of catch-up calls). The due times are the multiples of the period of the
    clock's own time, not counted from the first time seen: a replay of a run's /clock ticks
    at the instants the run did (counted from the first /clock, a replayed shape planner
    planned up to 70 ms away from the recorded plans). Never due on the first time seen; a
    clock that goes back by more than two periods (a simulator reset) starts it again. Times
    in integer nanoseconds, as a ROS clock gives them.
    """

    def __init__(self, period_s: float) -> None:
        if not (math.isfinite(period_s) and period_s > 0):
            raise ConfigError(f"period_s must be a positive finite number of seconds, got {period_s!r}")
        self.period_ns = max(1, round(period_s * 1e9))
        self.next_ns: int | None = None

    def due(self, now_ns: int) -> bool:
        """Whether the work is due at clock time ``now_ns`` (0 = no time yet: never due)."""
        if now_ns <= 0:
            return False
        following = (now_ns // self.period_ns + 1) * self.period_ns  # the next multiple after now
        if self.next_ns is None or now_ns < self.next_ns - 2 * self.period_ns:
            self.next_ns = following
            return False
        if now_ns < self.next_ns:
            return False
        self.next_ns = following
        return True
