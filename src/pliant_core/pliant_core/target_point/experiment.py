"""Experiment mode of the target-point task, in one process, no DDS, deterministic.

Plan three contacts, place pushing fingers there, push the target along a line.

The same core objects as the node graph: :func:`plan_contacts` (the ``target_planner``
node), one :class:`TargetFinger` per finger (one ``finger_controller`` process each), the
simulator (``deformable_sim``) with its pushing fingers placed at the plan, and the same
timeline — fingers placed at t = 0, the motion starting ``settle_s`` later.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from pliant_core.deformable.config import build_simulator, replace_fingers
from pliant_core.deformable.config import resolve as resolve_sim
from pliant_core.errors import ConfigError
from pliant_core.params import resolve_table
from pliant_core.target_point.phases import TargetTask
from pliant_core.target_point.task import (
    CONTROL_PARAMS,
    PLANNER_PARAMS,
    TargetFinger,
    TargetTrace,
    share_laws,
)


@dataclass
class TargetResult:
    """One target-point experiment: its metrics, its trace and each integral's held time."""

    metrics: dict[str, float]
    trace: TargetTrace
    integral_held_s: tuple[float, ...] = ()  # per finger: measurement time its integral was held


def run_target_experiment(sim_params: Mapping[str, Any], planner_params: Mapping[str, Any],
                          control_params: Mapping[str, Any] | Sequence[Mapping[str, Any]], *,
                          label: str = "target", progress: Callable[[float, float], None] | None = None
                          ) -> TargetResult:
    """``control_params``: one mapping for all three fingers, or one per finger (0, 1, 2)."""
    sp = resolve_sim(sim_params)
    pp = resolve_table(PLANNER_PARAMS, planner_params, "target_planner")
    per_finger = [control_params] * 3 if isinstance(control_params, Mapping) else list(control_params)
    if len(per_finger) != 3:
        raise ConfigError(f"the target task has three finger controllers, got {len(per_finger)} parameter sets")
    cps = [resolve_table(CONTROL_PARAMS, {**c, "finger": k}, "finger_controller (target)")
           for k, c in enumerate(per_finger)]
    sim = build_simulator({**sim_params, "n_fingers": 0, "finger_nodes": []})
    if not sp["target_point"]:
        raise ConfigError("the target task needs a target_point in the object parameters")
    task = TargetTask(pp)  # the target_planner node's sequence
    start = sim.target_position()
    plan = task.make_plan(sim.boundary(), sim.mesh.inward_normals(), start)
    if sp["finger_mode"] != "pushing":
        raise ConfigError("the target task needs finger_mode: pushing in the object parameters")
    # The fingers are placed at once, and each controller arms on its first measurement.
    sim = replace_fingers(sim, sim_params, list(plan.indices))
    fingers = [TargetFinger(k, plan.directions, cps[k]) for k in range(3)]
    for k in range(3):
        task.arm(k)
    if task.start_check(sim.finger_positions(), 0.0) != "start":
        raise ConfigError("the placed fingers are not at the planned contacts")
    task.start(sim.t, start, sim.boundary(), label=label)
    sub = max(1, round(1.0 / cps[0]["control_rate_hz"] / sim.cfg.dt))
    goal = task.goal
    next_progress = 1.0
    while not task.finished(sim.t + 1e-9):
        t = sim.t
        x = sim.target_position()
        x_d, v_d = task.reference(t)
        forces = np.array([f.update(t, x, x_d, v_d) for f in fingers])
        if any([f.law_due(t) for f in fingers]):  # the same t for all three: all due together
            share_laws(fingers, t)
        sim.set_forces([0, 1, 2], forces[:, None] * plan.directions)
        for k, f in enumerate(fingers):
            task.observe_port(k, t, f.port.energy, f.port.alpha, f.force)
        sim.step(sub)
        task.observe_contacts(np.einsum("ij,ij->i", sim.contact_forces(), plan.directions))
        err = task.observe_target(sim.t, sim.target_position())
        if progress is not None and err is not None and sim.t >= next_progress:
            progress(sim.t, err)
            next_progress += 1.0
    trace = task.trace
    assert trace is not None
    out = task.finish()
    out["target_displacement_m"] = float(np.linalg.norm(goal - start))
    return TargetResult(metrics=out, trace=trace, integral_held_s=tuple(f.frozen_s for f in fingers))
