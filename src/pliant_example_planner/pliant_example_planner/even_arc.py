"""``even_arc``: a shape planner that spaces the contacts evenly along the desired curve.

It shows everything a planner plug-in needs: a factory taking a
:class:`~pliant_core.shape.registry.PlannerContext` (the desired curve, its checked
parameters, the object's), its own ``PARAMS`` (declared by the shape_planner node as ROS
parameters, with ranges and descriptions), the
:class:`~pliant_core.shape.planners.ShapePlanner` Protocol (``plan``, ``reference``,
``state``, ``restore``, ``solve_times``) and clear errors.

The method: the n contacts go to n points a curve length / n apart, in the contacts' own
cyclic order; of ``even_arc_phases`` evenly spread starting places the one nearest the first
measured contacts (least Σ |C(s_i) − p_i|²) is kept. Planned once, from the first contacts;
a contact asked to move farther than ``max_contact_displacement`` is refused (PlanningError).
"""

from __future__ import annotations

import time
from typing import ClassVar

import numpy as np
from numpy.typing import NDArray

from pliant_core.errors import InputError
from pliant_core.params import Param
from pliant_core.shape.curves import Curve
from pliant_core.shape.planners import check_reachable
from pliant_core.shape.registry import PlannerContext

FloatArray = NDArray[np.float64]


class EvenArcPlanner:
    name = "even_arc"

    def __init__(self, curve: Curve, *, phases: int, max_displacement: float) -> None:
        self.curve = curve
        self.phases = int(phases)
        self.max_displacement = float(max_displacement)
        self.targets: FloatArray | None = None
        self.solve_times: list[float] = []

    def plan(self, contacts: FloatArray, boundary: FloatArray | None = None) -> FloatArray:
        if self.targets is None:
            p = np.asarray(contacts, dtype=float)
            if p.ndim != 2 or p.shape[1] != 2 or len(p) < 3 or not np.all(np.isfinite(p)):
                raise InputError(f"even_arc: needs at least 3 finite contacts (n, 2), got shape {p.shape}")
            t0 = time.perf_counter()
            self.targets = self._spread(p)
            self.solve_times.append(time.perf_counter() - t0)
            check_reachable(self.targets, p, self.max_displacement)
        return self.targets

    def _spread(self, p: FloatArray) -> FloatArray:
        n, length = len(p), self.curve.length
        x, y = p[:, 0], p[:, 1]
        ccw = float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y)) >= 0.0  # the contacts' order
        steps = np.arange(n) * (length / n) * (1.0 if ccw else -1.0)
        best, best_cost = p, np.inf
        for phase in np.linspace(0.0, length, self.phases, endpoint=False):
            pts = self.curve.point_at(np.mod(phase + steps, length))
            cost = float(np.sum((pts - p) ** 2))
            if cost < best_cost:
                best, best_cost = pts, cost
        return np.asarray(best, dtype=float)

    def reference(self, contacts: FloatArray) -> FloatArray:
        return self.plan(contacts)

    def state(self) -> dict[str, FloatArray]:
        return {} if self.targets is None else {"targets": self.targets}

    def restore(self, state: dict[str, FloatArray]) -> None:
        if "targets" in state:
            t = np.asarray(state["targets"], dtype=float)
            if t.ndim != 2 or t.shape[1] != 2 or not np.all(np.isfinite(t)):
                raise ValueError(f"checkpoint targets: shape {t.shape}, needs (n, 2) finite points")
            self.targets = t


class EvenArc:
    """The factory the entry point names: builds the planner from the node's parameters."""

    PARAMS: ClassVar[dict[str, Param]] = {
        "even_arc_phases": Param(720, "even_arc: starting places tried along the curve", 1, 1_000_000),
    }

    def __call__(self, ctx: PlannerContext) -> EvenArcPlanner:
        return EvenArcPlanner(ctx.curve, phases=ctx.params["even_arc_phases"],
                              max_displacement=ctx.params["max_contact_displacement"])


build = EvenArc()
