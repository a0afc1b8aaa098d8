"""Needle EKF step time (``scripts/pliant bench ekf``): one tracker sample = predict over
25 ms (40 Hz) + gated Joseph update, as the needle_ekf node runs it. Goal: ≤ 0.3 ms.

Prints median, p99 and max over 5,000 steps for the default one covariance sub-step per sample and
for four, and the ratio of each to the goal, measured side by side in this run.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from pliant_core.needle.ekf import EkfConfig, NeedleEKF
from pliant_core.needle.kinematics import q_from_pose, step_pose

GOAL_MS = 0.3


def measure(max_substep: float, n: int = 5000) -> np.ndarray:
    rng = np.random.default_rng(1)
    f = NeedleEKF(np.zeros(6), np.eye(6) * 1e-6, EkfConfig(kappa=10.0, max_substep=max_substep))
    g = np.eye(4)
    out = np.empty(n)
    for k in range(n):
        u2 = 2.0 if (k // 40) % 2 else 0.0
        g = step_pose(g, 0.005, u2, 10.0, 0.025)
        z = g[:3, 3] + rng.normal(scale=5e-4, size=3)
        t0 = time.perf_counter()
        f.predict(0.025, 0.005, u2)
        f.update(z)
        out[k] = (time.perf_counter() - t0) * 1e3
    assert np.isfinite(q_from_pose(g)).all()
    return out


def main() -> None:
    argparse.ArgumentParser(prog="pliant bench ekf", description=__doc__,
                            formatter_class=argparse.RawDescriptionHelpFormatter).parse_args()
    print(f"EKF step = predict 25 ms + update, 5,000 steps; goal ≤ {GOAL_MS} ms")
    for sub in (0.025, 0.00625):
        ms = measure(sub)
        p50, p99 = float(np.median(ms)), float(np.percentile(ms, 99))
        print(f"  covariance sub-step {sub * 1e3:5.2f} ms: median {p50:.3f} ms, p99 {p99:.3f} ms, "
              f"max {ms.max():.3f} ms; "
              f"median / goal = {p50 / GOAL_MS:.2f}, p99 / goal = {p99 / GOAL_MS:.2f}")


if __name__ == "__main__":
    main()
