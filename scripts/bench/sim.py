"""Benchmark of the deformable-object simulator core (``scripts/pliant bench sim``).

Prints, for the default 36-contact disc and for meshes of about 1,000 and 5,000 points:
steps per second, nanoseconds per spring per step, the real-time factor at the default
step, peak memory, and the speed-up over a straightforward per-spring Python loop written
here — all measured side by side in this one run. The node mass is kept at the default
disc's, so the default dt is stable for every size.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
import tracemalloc

import numpy as np

from pliant_core.deformable import FingerConfig, ModelConfig, Simulator, disc_mesh
from pliant_core.deformable.config import SIM_PARAMS

DT = float(SIM_PARAMS["dt"].default)
NODE_MASS = float(SIM_PARAMS["total_mass"].default) / 127
CASES = [("default disc", 36, 0), ("~1,000 points", 112, 18), ("~5,000 points", 250, 40)]


def loop_step(sim: Simulator, x: list[list[float]], v: list[list[float]]) -> None:
    """The reference: one semi-implicit Euler step, one spring at a time (no fingers)."""
    n = len(x)
    f = [[0.0, 0.0] for _ in range(n)]
    for s in range(len(sim.l0)):
        i, j = int(sim.i[s]), int(sim.j[s])
        dx, dy = x[j][0] - x[i][0], x[j][1] - x[i][1]
        length = math.sqrt(dx * dx + dy * dy)
        ex, ey = dx / length, dy / length
        rel = (v[j][0] - v[i][0]) * ex + (v[j][1] - v[i][1]) * ey
        mag = sim.k[s] * (length - sim.l0[s]) + sim.c[s] * rel
        f[i][0] += mag * ex
        f[i][1] += mag * ey
        f[j][0] -= mag * ex
        f[j][1] -= mag * ey
    cg, dt = sim.cfg.ground_damping, sim.cfg.dt
    for p in range(n):
        inv_m = sim.inv_m[p]
        v[p][0] += dt * (f[p][0] - cg * v[p][0]) * inv_m
        v[p][1] += dt * (f[p][1] - cg * v[p][1]) * inv_m
        x[p][0] += dt * v[p][0]
        x[p][1] += dt * v[p][1]


def best_rate(sim: Simulator, steps: int, repeats: int = 5) -> float:
    best = math.inf
    for _ in range(repeats):
        t = time.perf_counter()
        sim.step(steps)
        best = min(best, (time.perf_counter() - t) / steps)
    return best


def make(nb: int, rings: int, fingers: bool) -> Simulator:
    mesh = disc_mesh(0.05, nb, rings or None)
    fs = [FingerConfig(node=round(k * nb / 36) % nb) for k in range(36)] if fingers else []
    limit = Simulator(mesh, ModelConfig(total_mass=NODE_MASS * mesh.n_points, dt=1e-6), fs).dt_limit
    cfg = ModelConfig(total_mass=NODE_MASS * mesh.n_points, dt=DT if DT < limit else 0.9 * limit)
    sim = Simulator(mesh, cfg, fs)
    rng = np.random.default_rng(0)
    sim.state.xv[:2, : sim.n] += rng.normal(scale=1e-4, size=(2, sim.n))
    return sim


def main() -> int:
    argparse.ArgumentParser(prog="pliant bench sim", description=__doc__,
                            formatter_class=argparse.RawDescriptionHelpFormatter).parse_args()
    print(f"deformable-object core benchmark: semi-implicit Euler, dt = {DT * 1e3:g} ms (the default)")
    print(f"numpy {np.__version__}; each figure is the best of 5 runs\n")
    per_spring = []
    for label, nb, rings in CASES:
        sim = make(nb, rings, fingers=True)
        steps = max(200, int(2e6 / sim.mesh.n_springs))
        sim.step(50)
        t_step = best_rate(sim, steps)
        # Memory in a separate pass: tracemalloc slows every numpy allocation down.
        tracemalloc.start()
        probe = make(nb, rings, fingers=True)
        probe.step(100)
        _, peak = tracemalloc.get_traced_memory()
        tracemalloc.stop()
        dt = sim.cfg.dt
        bare = make(nb, rings, fingers=False)
        t_bare = best_rate(bare, steps)
        ref = make(nb, rings, fingers=False)
        x = [list(p) for p in ref.positions()]
        v = [list(p) for p in ref.velocities()]
        loop_steps = max(3, int(20000 / ref.mesh.n_springs))
        t0 = time.perf_counter()
        for _ in range(loop_steps):
            loop_step(ref, x, v)
        t_loop = (time.perf_counter() - t0) / loop_steps
        ref.step(loop_steps)
        agree = float(np.abs(np.asarray(x) - ref.positions()).max())
        s = sim.mesh.n_springs
        ns = t_step * 1e9 / s
        per_spring.append((sim.mesh.n_points, ns))
        print(f"{label}: {sim.mesh.n_points} points, {s} springs, 36 fingers")
        print(f"  steps per second          {1 / t_step:12,.0f}")
        print(f"  ns per spring per step    {ns:12.1f}   (without fingers {t_bare * 1e9 / s:.1f})")
        note = " (the default step)" if dt == DT else " (largest stable step below the default)"
        print(f"  real-time factor {dt / t_step:.1f}x at dt = {dt * 1e3:.3g} ms{note}")
        print(f"  peak memory (tracemalloc) {peak / 2**20:12.2f} MiB")
        print(f"  per-spring Python loop    {t_loop * 1e3:12.3f} ms/step → vectorised is {t_loop / t_bare:.1f}x faster"
              f" (same physics, positions agree to {agree:.1e} m after {loop_steps} steps)")
        print()
    (n1, ns1), (n2, ns2) = per_spring[1], per_spring[2]
    print(f"growth: {n2 / n1:.1f}x the points costs {ns2 / ns1:.2f}x per spring (1.00 = linear in the mesh size)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
