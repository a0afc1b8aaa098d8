"""How straight the target point goes (``scripts/pliant bench target_path [--moves N]``).

The target_point scenario's object and gains in experiment mode, N seeded 15 mm moves (30 % of
the radius) in directions drawn from seed 19, under PI and passivity control, with the old
0.2 N preload and with the shipped one, side by side: the largest sideways distance from the
straight line start → goal (``path_deviation_max_m``), the overshoot past the goal, the final
error, the least observer energy and the largest pull. Goals (issue "beyond the dissertation's
accuracy"): sideways ≤ 2 mm on every move, final error < 0.5 mm, observer energy ≥ −1e-9 J
under passivity, no pull. The last line is one JSON object.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from typing import Any

import numpy as np

from pliant_core.target_point.experiment import run_target_experiment
from pliant_core.target_point.task import CONTROL_PARAMS
from pliant_orchestrator.experiment import target_parameters
from pliant_orchestrator.scenario import load_scenario


def scenario_params() -> tuple[dict[str, Any], dict[str, Any], list[dict[str, Any]]]:
    return target_parameters(load_scenario("target_point"))


def moves(n: int, control: str, preload: float | None) -> dict[str, float]:
    sim, plan, ctl = scenario_params()
    extra = {} if preload is None else {"preload": preload}
    out: dict[str, list[float]] = {k: [] for k in ("path_deviation_max_m", "overshoot_max_m", "target_error_final_m",
                                                     "min_observer_energy_j", "max_pull_force_n")}
    for a in np.random.default_rng(19).uniform(0, 2 * np.pi, n):
        goal = [0.015 * math.cos(a), 0.015 * math.sin(a)]
        m = run_target_experiment(sim, {**plan, "goal": goal},
                                  [{**c, "target_control": control, **extra} for c in ctl]).metrics
        for k in out:
            out[k].append(float(m[k]))
    dev = np.array(out["path_deviation_max_m"])
    return {"sideways_median_m": float(np.median(dev)), "sideways_max_m": float(dev.max()),
            "within_2mm": int(np.sum(dev <= 2e-3)), "overshoot_max_m": max(out["overshoot_max_m"]),
            "final_max_m": max(out["target_error_final_m"]), "energy_min_j": min(out["min_observer_energy_j"]),
            "pull_max_n": max(out["max_pull_force_n"])}


def main() -> None:
    ap = argparse.ArgumentParser(prog="pliant bench target_path", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--moves", type=int, default=24, help="seeded moves per cell (default 24)")
    n = ap.parse_args().moves
    shipped = float(scenario_params()[2][0].get("preload", CONTROL_PARAMS["preload"].default))
    print(f"target point, {n} seeded 15 mm moves per cell; preload 0.2 N (before) vs {shipped:g} N (shipped)")
    print(f"{'control':>9} | {'preload':>7} | {'sideways median':>15} | {'max':>7} | {'≤ 2 mm':>6} | "
          f"{'overshoot':>9} | {'final max':>9} | {'min E':>9} | {'pull':>5} | s")
    cells: dict[str, Any] = {}
    for control in ("pi", "passivity"):
        for preload in (0.2, None):
            t0 = time.perf_counter()
            r = moves(n, control, preload)
            label = f"{0.2 if preload is not None else shipped:g}"
            cells[f"{control}_{label}N"] = r
            print(f"{control:>9} | {label + ' N':>7} | {r['sideways_median_m'] * 1e3:12.2f} mm | "
                  f"{r['sideways_max_m'] * 1e3:4.2f} mm | {r['within_2mm']:>3}/{n} | "
                  f"{r['overshoot_max_m'] * 1e3:6.2f} mm | {r['final_max_m'] * 1e3:6.3f} mm | "
                  f"{r['energy_min_j']:9.2e} | {r['pull_max_n']:5.3f} | {time.perf_counter() - t0:.0f}", flush=True)
    print(json.dumps({"moves": n, "cells": cells}))


if __name__ == "__main__":
    main()
