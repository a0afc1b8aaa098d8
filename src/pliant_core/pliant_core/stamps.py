"""Stamps are input too: which message stamps a receiver may use.

A message stamped in the far future, before time began, or not a time at all must not reach
a node's clock, filter or controller (one far-future joint state used to make a needle
controller wait out 2^31 s with the needle stopped).
"""

from __future__ import annotations

import math

FUTURE_TOLERANCE_S = 5.0  # a sim-time receiver's /clock may lag its sender's under load


def stamp_problem(t: float, now: float, future_tolerance_s: float = FUTURE_TOLERANCE_S) -> str | None:
    """Why a message stamped ``t`` (s) may not be used by a receiver whose clock reads ``now`` (s).

    ``now`` ≤ 0 (a sim-time clock before its first /clock) bounds nothing but the sign.

    Returns:
        The reason, or None when the stamp may be used.
    """
    if not math.isfinite(t):
        return f"stamp {t!r} is not a time"
    if t < 0.0:
        return f"stamp {t:.9g} s is negative"
    if now > 0.0 and t > now + future_tolerance_s:
        return f"stamp {t:.9g} s is {t - now:.3g} s ahead of this node's clock (tolerance {future_tolerance_s:g} s)"
    return None


def time_problem(sec: int, nanosec: int, now: float, future_tolerance_s: float = FUTURE_TOLERANCE_S) -> str | None:
    """:func:`stamp_problem` of a ``builtin_interfaces/Time`` (``sec``, ``nanosec``).

    A nanosecond field of 1e9 or more is no time either (read as seconds it would put the
    message up to 4.3 s ahead, where it passed as the newest and pushed genuine ones out).
    """
    if not 0 <= nanosec < 1_000_000_000:
        return f"stamp {sec} s {nanosec} ns is not a time (nanoseconds must be below 1e9)"
    return stamp_problem(float(sec) + float(nanosec) * 1e-9, now, future_tolerance_s)
