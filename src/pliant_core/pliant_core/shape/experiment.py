"""Experiment mode: the shape-control loop in one process, no DDS, deterministic.

The same core objects as the node graph — simulator, planner, finger controller — stepped in
lockstep: the planner at ``plan_rate_hz``, the controller at ``control_rate_hz``, the
simulator at its own dt in between.

``command_delay_s`` models the transport delay of a real loop: each command takes effect that
much sim time after the measurement it answers (rounded to the simulator's dt; until then the
finger keeps its previous command). It tells offline how much loop latency a set of gains
tolerates — the graph's own latency is what ``deformable_sim`` reports as
``loop_latency_p50_s`` / ``loop_latency_p99_s``.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from pliant_core.deformable.config import build_simulator
from pliant_core.deformable.model import Simulator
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

FloatArray = NDArray[np.float64]


@dataclass
class ShapeResult:
    """One shape experiment: its metrics and its trace."""

    metrics: dict[str, float]
    trace: ShapeTrace


def run_shape_experiment(sim_params: Mapping[str, Any], planner_params: Mapping[str, Any],
                         controller_params: Mapping[str, Any] | Sequence[Mapping[str, Any]], *, label: str = "shape",
                         progress: Callable[[float, float], None] | None = None,
                         command_delay_s: float = 0.0) -> ShapeResult:
    """One shape-control run in one process: the object, the planner and the finger control.

    ``controller_params`` is one table for all fingers or one per controller node (their
    ``fingers`` split the object's); each command takes effect ``command_delay_s`` after the
    state it answers (0–1 s).
    """
    if not (math.isfinite(command_delay_s) and 0.0 <= command_delay_s <= 1.0):
        raise ConfigError(f"command_delay_s must be between 0 and 1 s, got {command_delay_s!r}")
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
    delay_steps = round(command_delay_s / sim.cfg.dt)
    in_flight: deque[tuple[int, list[tuple[list[int], FloatArray, bool]]]] = deque()  # (due sim step, commands)
    sim_step = 0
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
        commands = []
        for controller, ids, ids_arr, model in controllers:
            ff = model.contact_forces(desired)[ids_arr] if model is not None else None
            u = controller.update(contacts[ids_arr], velocities[ids_arr], desired[ids_arr], dt_c, ff)
            commands.append((ids, u, controller.mode == "position"))
        if not delay_steps:
            _apply(sim, commands)
            sim.step(sub)
        else:
            in_flight.append((sim_step + delay_steps, commands))
            for _ in range(sub):
                while in_flight and in_flight[0][0] <= sim_step:
                    _apply(sim, in_flight.popleft()[1])
                sim.step(1)
                sim_step += 1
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


def _apply(sim: Simulator, commands: Sequence[tuple[list[int], FloatArray, bool]]) -> None:
    for ids, u, position in commands:
        if position:
            sim.set_position_targets(ids, u)
        else:
            sim.set_forces(ids, u)
