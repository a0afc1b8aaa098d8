"""Needle: graph vs experiment mode on the same seeded targets (``scripts/pliant bench needle``).

For each of N seeds (default 10) — the targets and believed curvatures of ``pliant
experiment needle_insertion --seeds N`` (target from seed 1000 + k, curvature alternating 20 %
low and high, tracker noise seed 1000 + k) — one experiment-mode run and one graph run
(``pliant run``, free-running at 1.0x, its own domain id) with the same ``--set`` overrides.
Prints each seed's true tip error in both modes, the medians and their ratio (goal: graph
within 1.5x of experiment mode), and last one JSON line with the numbers.
Options: ``--seeds N``.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "src" / "pliant_core"))

from pliant_core.needle.task import feasible_target  # noqa: E402

TRUE_CURVATURE = 10.0  # the scenario's needle_actuator.true_curvature


def overrides(k: int) -> list[str]:
    rng = np.random.default_rng(1000 + k)
    kappa_hat = TRUE_CURVATURE * (0.8 if k % 2 == 0 else 1.2)
    target = feasible_target(rng, min(TRUE_CURVATURE, kappa_hat))
    sets = {"needle_target.target": json.dumps([round(float(v), 9) for v in target]),
            "needle_controller.curvature": f"{kappa_hat:g}", "needle_ekf.curvature": f"{kappa_hat:g}",
            "magnetic_tracker.seed": str(1000 + k)}
    return [a for key, v in sets.items() for a in ("--set", f"{key}={v}")]


def tip_error(mode: str, k: int, run_dir: Path) -> float:
    extra = ["--domain-id", str(60 + k % 20), "--quiet", "--no-expect"] if mode == "run" else []
    res = subprocess.run([sys.executable, "-m", "pliant_orchestrator.cli", mode, "needle_insertion",
                          "--run-dir", str(run_dir), *extra, *overrides(k)], cwd=ROOT, capture_output=True,
                         text=True, check=False)
    try:
        return float(json.loads((run_dir / "summary.json").read_text())["metrics"]["tip_error_m"])
    except (OSError, KeyError, ValueError):
        print(f"  seed {k} {mode}: no tip error (exit {res.returncode}): {res.stdout[-500:]}{res.stderr[-500:]}")
        return float("nan")


def main() -> None:
    ap = argparse.ArgumentParser(prog="pliant bench needle", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=int, default=10)
    a = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="pliant-needle-bench-"))
    exp, graph = [], []
    print(f"{'seed':>4}  {'experiment mm':>13}  {'graph mm':>8}  {'graph / exp':>11}")
    for k in range(a.seeds):
        e = tip_error("experiment", k, tmp / f"exp{k}")
        g = tip_error("run", k, tmp / f"graph{k}")
        exp.append(e)
        graph.append(g)
        print(f"{k:4d}  {e * 1e3:13.3f}  {g * 1e3:8.3f}  {g / e:11.2f}", flush=True)
    me, mg = float(np.nanmedian(exp)), float(np.nanmedian(graph))
    print(f"median: experiment {me * 1e3:.3f} mm, graph {mg * 1e3:.3f} mm, graph / experiment {mg / me:.2f} "
          f"(goal <= 1.5); max: experiment {np.nanmax(exp) * 1e3:.3f} mm, graph {np.nanmax(graph) * 1e3:.3f} mm; "
          f"graph runs under 1 mm: {sum(g < 1e-3 for g in graph)} of {len(graph)}")
    print(json.dumps({"seeds": a.seeds, "experiment_median_m": me, "graph_median_m": mg, "ratio": mg / me,
                      "experiment_m": exp, "graph_m": graph}))


if __name__ == "__main__":
    main()
