"""Experiment mode: the shape-control loop in one process, no DDS, deterministic.

The same core objects as the node graph — simulator, planner, finger controller — stepped in
lockstep: the planner at ``plan_rate_hz``, the controller at ``control_rate_hz``, the
simulator at its own dt in between.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from pliant_core.deformable.config import build_simulator
from pliant_core.errors import ConfigError
from pliant_core.params import resolve_table
from pliant_core.shape.metrics import ShapeMetrics
from pliant_core.shape.task import (
    CONTROLLER_PARAMS,
    make_controller,
    make_planner,
    object_model,
    planner_table,
)
from pliant_core.shape.trace import ShapeTrace


@dataclass
class ShapeResult:
    metrics: dict[str, float]
    trace: ShapeTrace


def run_shape_experiment(sim_params: Mapping[str, Any], planner_params: Mapping[str, Any],
                         controller_params: Mapping[str, Any] | Sequence[Mapping[str, Any]], *, label: str = "shape",
                         progress: Callable[[float, float], None] | None = None) -> ShapeResult:
    sim = build_simulator(sim_params)
    pp = resolve_table(planner_table(planner_params), planner_params, "shape_planner")
    planner = make_planner(pp, sim_params)
    # One controller per finger_controller node (each drives its own fingers, as in the graph).
    groups = [controller_params] if isinstance(controller_params, Mapping) else list(controller_params)
    controllers = []
    for params in groups:
        ctrl, ids, cp = make_controller(resolve_table(CONTROLLER_PARAMS, params, "finger_controller"), sim_params)
        model = object_model(sim_params, cp["model_stiffness_scale"]) if cp["feedforward"] else None
        controllers.append((ctrl, ids, np.asarray(ids), model))
    covered = sorted(i for _, ids, _, _ in controllers for i in ids)
    if covered != list(range(sim.nf)):
        raise ConfigError(f"the finger controllers drive fingers {covered}; every finger 0..{sim.nf - 1} "
                          "must be driven exactly once")
    dt_c = 1.0 / cp["control_rate_hz"]
    sub = max(1, round(dt_c / sim.cfg.dt))
    dt_c = sub * sim.cfg.dt
    plan_every = max(1, round(1.0 / (pp["plan_rate_hz"] * dt_c)))
    radius = float(np.max(np.linalg.norm(sim.mesh.boundary - sim.mesh.boundary.mean(axis=0), axis=1)))
    metrics = ShapeMetrics(radius)
    curve = planner.curve
    trace = ShapeTrace(label=label, desired_curve=curve.vertices, boundary_initial=sim.boundary())
    contacts = sim.finger_positions()
    desired = planner.plan(contacts, sim.boundary())
    steps = round(pp["task_duration_s"] / dt_c)
    for k in range(steps + 1):
        contacts = sim.finger_positions()
        if k and k % plan_every == 0:
            desired = planner.plan(contacts, sim.boundary())
        ref = planner.reference(contacts)
        r = metrics.update(sim.t, contacts, ref, sim.contact_forces())
        trace.t.append(sim.t)
        trace.rms.append(r)
        if k == steps:
            break
        velocities = sim.finger_velocities()
        for controller, ids, ids_arr, model in controllers:
            ff = model.contact_forces(desired)[ids_arr] if model is not None else None
            u = controller.update(contacts[ids_arr], velocities[ids_arr], desired[ids_arr], dt_c, ff)
            if controller.mode == "position":
                sim.set_position_targets(ids, u)
            else:
                sim.set_forces(ids, u)
        sim.step(sub)
        if progress is not None and k % max(1, steps // 20) == 0:
            progress(sim.t, r)
    trace.boundary_final = sim.boundary()
    trace.contacts_final = sim.finger_positions()
    trace.desired_contacts = np.asarray(planner.reference(sim.finger_positions()))
    out = metrics.summary()
    solve = np.asarray(planner.solve_times) if planner.solve_times else np.zeros(1)
    out["planner_solve_time_max_s"] = float(solve.max())
    out["planner_solve_time_p99_s"] = float(np.percentile(solve, 99))
    out = {k: v for k, v in out.items() if not (isinstance(v, float) and math.isnan(v))} | {
        k: v for k, v in out.items() if isinstance(v, float) and math.isnan(v)}
    return ShapeResult(metrics=out, trace=trace)
