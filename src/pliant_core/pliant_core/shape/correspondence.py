"""Which point of the desired curve each contact should go to.

Geometry-based shortest distance (estimation-based planning (a)): each contact's
closest curve point, then the cyclic order of the contacts is restored by isotonic
regression on the unwrapped arc lengths (pool-adjacent-violators), so no two contacts swap
places along the curve.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from pliant_core.shape.curves import Curve

FloatArray = NDArray[np.float64]


def isotonic(y: FloatArray) -> FloatArray:
    """Least-squares non-decreasing fit of ``y`` (pool adjacent violators)."""
    vals: list[float] = []
    weights: list[int] = []
    for v in y:
        vals.append(float(v))
        weights.append(1)
        while len(vals) > 1 and vals[-2] > vals[-1]:
            w = weights[-2] + weights[-1]
            vals[-2] = (vals[-2] * weights[-2] + vals[-1] * weights[-1]) / w
            weights[-2] = w
            vals.pop()
            weights.pop()
    return np.repeat(np.asarray(vals), weights)


def unwrap_cyclic(s: FloatArray, length: float) -> FloatArray:
    """Arc lengths made increasing around the curve, starting from the first one."""
    out = np.asarray(s, dtype=float).copy()
    for k in range(1, len(out)):
        while out[k] < out[k - 1] - 0.5 * length:
            out[k] += length
        while out[k] > out[k - 1] + 0.5 * length:
            out[k] -= length
    return out


def ordered_params(curve: Curve, points: FloatArray, min_gap: float = 0.0) -> FloatArray:
    """Arc lengths on ``curve`` for ``points`` (CCW order), nearest and order-preserving.

    Returned values increase strictly (by ``min_gap``) and span less than one turn.
    """
    s, _ = curve.closest(points)
    u = unwrap_cyclic(s, curve.length)
    n = len(u)
    # Isotonic fit of u_k − k·gap keeps consecutive contacts at least min_gap apart.
    ramp = min_gap * np.arange(n)
    fitted = isotonic(u - ramp) + ramp
    if fitted[-1] - fitted[0] > curve.length - min_gap:  # squeeze into one turn
        span = curve.length - min_gap
        fitted = fitted[0] + (fitted - fitted[0]) * span / (fitted[-1] - fitted[0])
    return fitted


def shortest_distance_targets(curve: Curve, points: FloatArray) -> FloatArray:
    """Desired contact points: each contact's closest curve point, cyclic order preserved."""
    gap = 0.05 * curve.length / max(len(points), 1)
    return curve.point_at(ordered_params(curve, points, gap))
