"""Shape planners: solve time and closed-loop comparison (``scripts/pliant bench planner``).

1. Solve time for 36 contacts (a full plan from the current contacts, set-up reused and
   warm-started as in the node): median and p99 over 300 solves, for each planner.
2. The three planners in one table (experiment mode, model stiffness off by ±30 %): final
   RMS error, time to 1 % of the initial error, total finger travel.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time

import numpy as np

from pliant_core.deformable import disc_mesh
from pliant_core.deformable.statics import StaticModel
from pliant_core.shape.curves import curve_from_config
from pliant_core.shape.experiment import run_shape_experiment
from pliant_core.shape.planners import EstimationPlanner, OptimizationPlanner, ShortestDistancePlanner

SHAPES = {"ellipse": {"kind": "ellipse", "a": 0.06, "b": 0.04}, "square": {"kind": "square", "side": 0.0886}}
SIM = {"finger_mass": 0.2}


def timing() -> None:
    contacts = disc_mesh(0.05, 36).boundary
    model = StaticModel(disc_mesh(0.05, 36), 50.0, list(range(36)))
    print("planner solve time, 36 contacts, 300 solves each (ms)")
    print(f"{'shape':<9}{'planner':<19}{'median':>8}{'p99':>8}{'max':>8}")
    for name, spec in SHAPES.items():
        curve = curve_from_config(spec)
        opt = OptimizationPlanner(curve, stiffness=50.0)
        sd = ShortestDistancePlanner(curve)
        est = EstimationPlanner(curve, model)
        cases = {
            "optimization": lambda o=opt: o.replan(contacts),
            "shortest_distance": lambda s=sd: (setattr(s, "targets", None), s.plan(contacts)),
            "estimation": lambda e=est: e.plan(contacts, contacts),
        }
        for label, fn in cases.items():
            fn()
            times = []
            for _ in range(300):
                t = time.perf_counter()
                fn()
                times.append(time.perf_counter() - t)
            ms = np.asarray(times) * 1e3
            print(f"{name:<9}{label:<19}{np.median(ms):8.3f}{np.percentile(ms, 99):8.3f}{ms.max():8.3f}")
    print("goal: p99 <= 2 ms for 36 contacts\n")


def comparison() -> None:
    print("closed loop, experiment mode, 10 s, PI + robust control, 36 fingers")
    print(f"{'shape':<9}{'model k':>8}  {'planner':<19}{'final RMS [mm]':>15}{'% radius':>10}"
          f"{'t to 1 % [s]':>13}{'travel [m]':>11}{'peak F [N]':>11}")
    for name, spec in SHAPES.items():
        for scale in (0.7, 1.3):
            for planner in ("optimization", "estimation", "shortest_distance"):
                m = run_shape_experiment(SIM, {"planner": planner, "desired_shape": json.dumps(spec),
                                               "model_stiffness_scale": scale},
                                         {"model_stiffness_scale": scale}).metrics
                t1 = m["time_to_1pct_of_initial_s"]
                t1s = f"{t1:13.2f}" if math.isfinite(t1) else f"{'not reached':>13}"
                print(f"{name:<9}{scale:>7.0%}  {planner:<19}{m['rms_error_final_m'] * 1e3:15.5f}"
                      f"{m['rms_error_final_rel'] * 100:10.3f}{t1s}{m['finger_travel_m']:11.3f}"
                      f"{m['peak_finger_force_n']:11.3f}")


def main() -> int:
    argparse.ArgumentParser(prog="pliant bench planner", description=__doc__,
                            formatter_class=argparse.RawDescriptionHelpFormatter).parse_args()
    timing()
    comparison()
    return 0


if __name__ == "__main__":
    sys.exit(main())
