"""Needle EKF when the tracker's noise is not the one it assumes (``scripts/pliant bench
ekf_noise [--runs N]``). The filter is told σ = 0.5 mm; the simulated tracker has σ 0.3, 0.5,
0.8 and 1.2 mm. For each, the seeded runs of ``experiment needle_insertion --seeds N`` (the
believed curvature alternating 20 % low and high, the same targets and tracker seeds) with the
noise adaptation off and on, side by side: mean NEES of the 6 states against its 95 % band
for N runs, the share of genuine poses gated out (the simulated tracker sends no outlier), the
final σ̂, and the tip error. Then a step of the tracker noise mid-run (0.4 → 1.0 → 0.4 mm, each
10 s): how long σ̂ takes to come within 15 % of the new value.
Goals (issue "beyond the dissertation's accuracy"): NEES inside the band for σ 0.3–1.2 mm,
≤ 1 % gated out at 0.8 mm, a step tracked within 2 s. The last line is one JSON object.
"""

from __future__ import annotations

import argparse
import json
import time
from typing import Any

import numpy as np
from scipy.stats import chi2

from pliant_core.needle import task as nt
from pliant_core.needle.ekf import EkfConfig, NeedleEKF
from pliant_core.needle.kinematics import step_pose
from pliant_orchestrator.experiment import needle_parameters
from pliant_orchestrator.scenario import load_scenario

SIGMAS = (0.3e-3, 0.5e-3, 0.8e-3, 1.2e-3)


def seeded(p: dict[str, dict[str, Any]], sigma: float, adaptive: bool, runs: int) -> dict[str, float]:
    kappa = float(p["needle_actuator"].get("true_curvature", 10.0))
    nees, gated, seen, tip, sig = [], 0, 0, [], []
    for k in range(runs):
        rng = np.random.default_rng(1000 + k)
        kh = kappa * (0.8 if k % 2 == 0 else 1.2)
        target = nt.feasible_target(rng, min(kappa, kh))
        r = nt.run_needle_experiment(
            p["needle_actuator"], {**p["magnetic_tracker"], "seed": 1000 + k, "sigma": sigma},
            {**p["needle_ekf"], "curvature": kh, "adaptive_noise": adaptive},
            {**p["needle_controller"], "curvature": kh}, {**p["needle_target"], "target": target.tolist()})
        nees.append(r.metrics["nees_mean"])
        gated += int(r.metrics["ekf_rejected"])
        seen += int(np.sum(np.isfinite(np.asarray(r.trace.measured)[:, 0])))
        tip.append(r.metrics["tip_error_m"])
        sig.append(r.metrics["ekf_sigma_m"])
    return {"nees_mean": float(np.mean(nees)), "gated_fraction": gated / max(seen, 1),
            "sigma_final_m": float(np.median(sig)), "tip_median_m": float(np.median(tip)),
            "tip_max_m": float(np.max(tip))}


def step_response() -> dict[str, float]:
    """Seconds until σ̂ is within 15 % of the tracker's new σ, after each change, and stays so for 1 s."""
    rng = np.random.default_rng(5)
    f = NeedleEKF(np.zeros(6), np.diag([1e-8] * 3 + [1e-4] * 3), EkfConfig(kappa=8.0, sigma=0.5e-3))
    g, dt = np.eye(4), 0.025
    t_s, s_s = [], []
    for k in range(round(30.0 / dt)):
        t = (k + 1) * dt
        u2 = 2.0 if (k // 40) % 2 else 0.0
        g = step_pose(g, 0.005, u2, 10.0, dt)
        f.predict(dt, 0.005, u2)
        f.update(g[:3, 3] + rng.normal(scale=0.4e-3 if t < 10 or t >= 20 else 1.0e-3, size=3))
        t_s.append(t)
        s_s.append(f.sigma)
    t, s = np.array(t_s), np.array(s_s)
    out = {}
    for change, true, name in ((10.0, 1.0e-3, "up_s"), (20.0, 0.4e-3, "down_s")):
        ok = np.abs(s / true - 1) < 0.15
        for i in np.nonzero((t >= change) & ok)[0]:
            window = (t >= t[i]) & (t < t[i] + 1.0)
            if ok[window].all():
                out[name] = float(t[i] - change)
                break
        else:
            out[name] = float("inf")
    return out


def main() -> None:
    ap = argparse.ArgumentParser(prog="pliant bench ekf_noise", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--runs", type=int, default=30, help="seeded runs per cell (default 30)")
    args = ap.parse_args()
    m = args.runs
    lo, hi = chi2.ppf(0.025, 6 * m) / m, chi2.ppf(0.975, 6 * m) / m
    p = needle_parameters(load_scenario("needle_insertion"))
    print(f"needle EKF told σ 0.5 mm; {m} seeded runs per cell; NEES 95 % band [{lo:.2f}, {hi:.2f}]", flush=True)
    print(f"{'tracker σ':>10} | {'adapt':>5} | {'NEES':>6} | {'in band':>7} | {'gated out':>9} | {'σ̂ end':>7} | "
          f"{'tip median':>10} | {'tip max':>8} | s")
    rows: dict[str, Any] = {}
    for sigma in SIGMAS:
        for adaptive in (False, True):
            t0 = time.perf_counter()
            r = seeded(p, sigma, adaptive, m)
            inside = lo <= r["nees_mean"] <= hi
            rows[f"{sigma * 1e3:g}mm_{'on' if adaptive else 'off'}"] = {**r, "in_band": bool(inside)}
            print(f"{sigma * 1e3:8.2f}mm | {'on' if adaptive else 'off':>5} | {r['nees_mean']:6.2f} | "
                  f"{'yes' if inside else 'NO':>7} | {100 * r['gated_fraction']:8.2f}% | "
                  f"{r['sigma_final_m'] * 1e3:5.2f}mm | {r['tip_median_m'] * 1e3:8.3f}mm | "
                  f"{r['tip_max_m'] * 1e3:6.3f}mm | {time.perf_counter() - t0:.0f}", flush=True)
    step = step_response()
    print(f"noise step 0.4 → 1.0 mm: σ̂ within 15 % after {step['up_s']:.2f} s; 1.0 → 0.4 mm: after "
          f"{step['down_s']:.2f} s (goal ≤ 2 s)")
    print(json.dumps({"runs": m, "band": [float(lo), float(hi)], "cells": rows, "step": step}))


if __name__ == "__main__":
    main()
