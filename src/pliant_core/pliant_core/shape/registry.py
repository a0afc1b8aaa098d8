"""Shape planners by name: the three built in, and any a package registers.

A planner plug-in is a factory — a callable taking a :class:`PlannerContext` and returning an
object that satisfies :class:`~pliant_core.shape.planners.ShapePlanner` — declared in its
package's ``setup.py`` under the entry-point group ``pliant.shape_planners``::

    entry_points={"pliant.shape_planners": ["even_arc = lab_planner:build"]}

A factory may declare ``PARAMS`` (name → :class:`~pliant_core.deformable.config.Param`): the
``shape_planner`` node declares them as ROS parameters, ``--set shape_planner.NAME=…`` sets
them, and they reach the factory checked, in ``context.params``. Select the planner with
``--set shape_planner.planner=even_arc``; an unknown name is refused with the installed ones.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from importlib.metadata import entry_points
from typing import Any

from pliant_core.deformable.config import build_mesh, finger_nodes
from pliant_core.deformable.config import resolve as resolve_sim
from pliant_core.deformable.statics import StaticModel
from pliant_core.errors import ConfigError
from pliant_core.params import Param, Values
from pliant_core.shape.curves import Curve
from pliant_core.shape.planners import EstimationPlanner, OptimizationPlanner, ShapePlanner, ShortestDistancePlanner

GROUP = "pliant.shape_planners"


def object_model(sim_params: Mapping[str, Any], stiffness_scale: float) -> StaticModel:
    """What planners and controllers believe of the object: its linear static model.

    Uniform stiffness × ``stiffness_scale``, its fingers at their rest places.
    """
    p = resolve_sim(sim_params)
    mesh = build_mesh({**p, "regions": "[]"})
    return StaticModel(mesh, p["stiffness"] * stiffness_scale, finger_nodes(p, mesh.n_boundary))


@dataclass(frozen=True)
class PlannerContext:
    """What a planner factory is given: the desired curve, its parameters and the object's.

    Its parameters are the shape planner's own table and the factory's ``PARAMS``, resolved
    and checked.
    """

    curve: Curve
    params: Values
    sim_params: Mapping[str, Any]

    def model(self) -> StaticModel:
        """The object's static model at the planner's believed stiffness (``model_stiffness_scale``)."""
        return object_model(self.sim_params, self.params.model_stiffness_scale)

    def stiffness(self) -> float:
        """The believed spring stiffness, N/m."""
        scale: float = self.params.model_stiffness_scale
        return float(resolve_sim(self.sim_params)["stiffness"]) * scale


PlannerFactory = Callable[[PlannerContext], ShapePlanner]


def _shortest_distance(ctx: PlannerContext) -> ShapePlanner:
    return ShortestDistancePlanner(ctx.curve, max_displacement=ctx.params["max_contact_displacement"])


def _optimization(ctx: PlannerContext) -> ShapePlanner:
    return OptimizationPlanner(ctx.curve, stiffness=ctx.stiffness(), distance_weight=ctx.params["distance_weight"],
                               max_displacement=ctx.params["max_contact_displacement"])


def _estimation(ctx: PlannerContext) -> ShapePlanner:
    p = ctx.params
    return EstimationPlanner(ctx.curve, ctx.model(), n_features=p["estimation_rays"] or None,
                             gain=p["estimation_gain"], max_step=p["estimation_max_step"], broyden=p["broyden"],
                             max_displacement=p["max_contact_displacement"])


BUILTIN: dict[str, PlannerFactory] = {
    "optimization": _optimization, "estimation": _estimation, "shortest_distance": _shortest_distance}


def installed() -> list[str]:
    """The planners' names: the built-in ones, then those of installed packages."""
    extra = sorted({ep.name for ep in entry_points(group=GROUP)} - set(BUILTIN))
    return [*BUILTIN, *extra]


def planner_factory(name: str) -> PlannerFactory:
    """The factory of planner ``name`` (ConfigError listing the installed ones when unknown)."""
    if name in BUILTIN:
        return BUILTIN[name]
    found = [ep for ep in entry_points(group=GROUP) if ep.name == name]
    if not found:
        raise ConfigError(f"planner: unknown shape planner {name!r}; installed: {', '.join(installed())} "
                          f"(a package adds one under the entry-point group {GROUP})")
    try:
        factory = found[0].load()
    except Exception as exc:  # a third-party package that fails to import: say which
        raise ConfigError(f"planner: shape planner {name!r} ({found[0].value}) cannot be loaded: {exc}") from None
    if not callable(factory):
        raise ConfigError(f"planner: shape planner {name!r} ({found[0].value}) is not a factory (a callable "
                          "taking a PlannerContext)")
    return factory  # type: ignore[no-any-return]


def own_params(name: str) -> dict[str, Param]:
    """Planner ``name``'s own parameters (its factory's ``PARAMS``; none for the built-ins)."""
    return dict(getattr(planner_factory(name), "PARAMS", None) or {})
