"""Shape-control metrics.

Per-contact, total and RMS error; time to 5 % and 1 % of the initial RMS error (the earliest
time after which it stays below); finger travel; peak force.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


def shape_errors(contacts: FloatArray, desired: FloatArray) -> FloatArray:
    """|e_i| = |p_ci − p^d_i| per contact, m."""
    return np.asarray(np.linalg.norm(np.asarray(contacts) - np.asarray(desired), axis=1))


def rms(errors: FloatArray) -> float:
    """Root mean square of ``errors``."""
    return float(np.sqrt(np.mean(np.square(errors))))


def settle_time(t: FloatArray, values: FloatArray, threshold: float) -> float:
    """Earliest time after which ``values`` stay ≤ ``threshold`` (NaN if they never do)."""
    above = np.flatnonzero(values > threshold)
    if above.size == 0:
        return float(t[0])
    k = int(above[-1]) + 1
    return float(t[k]) if k < len(t) else math.nan


class ShapeMetrics:
    """Accumulates a run; ``summary`` gives the metrics of summary.json."""

    def __init__(self, radius: float) -> None:
        self.radius = radius
        self.t: list[float] = []
        self.rms: list[float] = []
        self.total: list[float] = []
        self.peak_force = 0.0
        self.travel = 0.0
        self._last: FloatArray | None = None
        self.errors = np.zeros(0)

    def update(self, t: float, contacts: FloatArray, desired: FloatArray, forces: FloatArray | None = None) -> float:
        """Take the contacts and forces at ``t``; returns the RMS error then, m."""
        e = shape_errors(contacts, desired)
        self.errors = e
        self.t.append(float(t))
        self.rms.append(rms(e))
        self.total.append(float(e.sum()))
        if forces is not None and len(forces):
            self.peak_force = max(self.peak_force, float(np.max(np.linalg.norm(forces, axis=1))))
        if self._last is not None:
            self.travel += float(np.linalg.norm(np.asarray(contacts) - self._last, axis=1).sum())
        self._last = np.array(contacts, dtype=float)
        return self.rms[-1]

    def state(self) -> dict[str, FloatArray]:
        """Everything ``summary`` needs, as arrays (a checkpoint: see :mod:`pliant_core.checkpoint`)."""
        out = {"radius": np.array(self.radius), "t": np.asarray(self.t), "rms": np.asarray(self.rms),
               "total": np.asarray(self.total), "peak_force": np.array(self.peak_force),
               "travel": np.array(self.travel), "errors": self.errors}
        if self._last is not None:
            out["last"] = self._last
        return out

    @classmethod
    def from_state(cls, state: dict[str, FloatArray]) -> ShapeMetrics:
        """The metrics a :meth:`state` describes (a checkpoint's), checked."""
        m = cls(float(state["radius"]))
        m.t, m.rms, m.total = (np.asarray(state[k], dtype=float).tolist() for k in ("t", "rms", "total"))
        if not len(m.t) == len(m.rms) == len(m.total):
            raise ValueError(f"checkpoint metrics: {len(m.t)} times, {len(m.rms)} RMS, {len(m.total)} totals")
        m.peak_force, m.travel = float(state["peak_force"]), float(state["travel"])
        m.errors = np.asarray(state["errors"], dtype=float)
        m._last = np.asarray(state["last"], dtype=float) if "last" in state else None
        return m

    def summary(self) -> dict[str, float]:
        """The run's metrics by name (the summary's ``metrics``)."""
        t, r = np.asarray(self.t), np.asarray(self.rms)
        r0 = float(r[0]) if len(r) else math.nan
        return {
            "rms_error_initial_m": r0,
            "rms_error_final_m": float(r[-1]) if len(r) else math.nan,
            "rms_error_final_rel": float(r[-1]) / self.radius if len(r) else math.nan,
            "total_error_final_m": self.total[-1] if self.total else math.nan,
            "max_contact_error_final_m": float(self.errors.max()) if self.errors.size else math.nan,
            "time_to_5pct_of_initial_s": settle_time(t, r, 0.05 * r0) - float(t[0]) if len(t) else math.nan,
            "time_to_1pct_of_initial_s": settle_time(t, r, 0.01 * r0) - float(t[0]) if len(t) else math.nan,
            "peak_finger_force_n": self.peak_force,
            "finger_travel_m": self.travel,
        }
