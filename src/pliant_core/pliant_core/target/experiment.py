"""Target-point experiment: plan three contacts, push the target along a line, in one process."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from pliant_core.deformable.config import build_mesh, build_simulator
from pliant_core.deformable.config import resolve as resolve_sim
from pliant_core.target.contacts import ContactPlan, optimal_contacts
from pliant_core.target.control import LineTrajectory, PassivityPort, TargetGains, TargetPI

FloatArray = NDArray[np.float64]


@dataclass
class TargetResult:
    metrics: dict[str, float]
    plan: ContactPlan
    t: list[float] = field(default_factory=list)
    target: list[FloatArray] = field(default_factory=list)
    desired: list[FloatArray] = field(default_factory=list)
    forces: list[FloatArray] = field(default_factory=list)
    energies: list[FloatArray] = field(default_factory=list)
    alphas: list[FloatArray] = field(default_factory=list)


def run_target_experiment(sim_params: Mapping[str, Any], goal: tuple[float, float], *, passivity: bool,
                          speed: float = 0.01, duration_s: float = 6.0, control_rate_hz: float = 100.0,
                          gains: TargetGains | None = None) -> TargetResult:
    sp = resolve_sim(sim_params)
    mesh = build_mesh(sp)
    start = tuple(float(v) for v in sp["target_point"])
    motion = np.subtract(goal, start)
    plan = optimal_contacts(mesh.boundary, mesh.inward_normals(), motion)
    sim = build_simulator({**sim_params, "finger_nodes": list(plan.indices), "finger_mode": "pushing",
                           "command_timeout_s": 0.0})
    g = gains or TargetGains(force_limit=float(sp["finger_force_limit"]))
    ctrl = TargetPI(plan.directions, g)
    sub = max(1, round(1.0 / control_rate_hz / sim.cfg.dt))
    h = sub * sim.cfg.dt
    ports = [PassivityPort(h) for _ in range(3)]
    traj = LineTrajectory(start=(start[0], start[1]), goal=(float(goal[0]), float(goal[1])), speed=speed)
    res = TargetResult(metrics={}, plan=plan)
    x_prev = sim.target_position()
    max_pull = 0.0
    peak = 0.0
    within: float | None = None
    steps = round(duration_s / h)
    for k in range(steps):
        t = sim.t
        x = sim.target_position()
        v = (x - x_prev) / h if k else np.zeros(2)
        x_prev = x
        x_d, v_d = traj.at(t)
        lam = ctrl.update(x, v, x_d, v_d, h)
        applied = np.array([port.step(lam[i], float(plan.directions[i] @ (v_d - v)), h, enabled=passivity)
                            for i, port in enumerate(ports)])
        sim.set_forces([0, 1, 2], applied[:, None] * plan.directions)
        sim.step(sub)
        fc = sim.contact_forces()
        along = np.einsum("ij,ij->i", fc, plan.directions)
        max_pull = max(max_pull, float(np.max(-along, initial=0.0)))
        peak = max(peak, float(np.max(applied)))
        err = float(np.linalg.norm(sim.target_position() - np.asarray(goal)))
        if err <= 1e-3 and within is None:
            within = sim.t
        elif err > 1e-3:
            within = None
        res.t.append(sim.t)
        res.target.append(sim.target_position())
        res.desired.append(x_d)
        res.forces.append(applied)
        res.energies.append(np.array([p.energy for p in ports]))
        res.alphas.append(np.array([p.alpha for p in ports]))
    energies = np.asarray(res.energies)
    res.metrics = {
        "target_error_final_m": float(np.linalg.norm(sim.target_position() - np.asarray(goal))),
        "time_to_1mm_s": within if within is not None else math.nan,
        "min_observer_energy_j": float(energies.min()),
        "peak_finger_force_n": peak,
        "max_pull_force_n": max_pull,
        "target_displacement_m": float(np.linalg.norm(motion)),
    }
    return res
