"""The shape-control task's flat parameters and their builders.

The parameters are shared by the nodes and the experiment mode; the builders turn them into
a curve, a planner, a controller and a model.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from typing import Any

import numpy as np

from pliant_core.deformable.config import build_mesh, finger_nodes
from pliant_core.deformable.config import resolve as resolve_sim
from pliant_core.errors import ConfigError, InputError
from pliant_core.params import Param, Values, resolve_table
from pliant_core.shape.control import MODES, FingerController, FingerGains
from pliant_core.shape.curves import Curve, curve_from_config
from pliant_core.shape.planners import ShapePlanner
from pliant_core.shape.registry import GROUP, PlannerContext, object_model, own_params, planner_factory

__all__ = ["CONTROLLER_PARAMS", "LIVE_GAINS", "PLANNER_PARAMS", "contact_guard", "desired_curve", "make_controller",
           "make_planner", "object_model", "planner_table"]

PLANNER_PARAMS: dict[str, Param] = {
    "planner": Param("optimization", "optimization | estimation | shortest_distance, or a plug-in's name "
                     f"(entry-point group {GROUP})"),
    "desired_shape": Param('{"kind": "ellipse", "a": 0.06, "b": 0.04}',
                           "desired closed curve as JSON: ellipse {a, b}, circle {radius}, rectangle {width, "
                           "height}, square {side}, polygon {vertices}, parametric {x, y: expressions of t}; "
                           "optional centre [x, y] m and rotation rad"),
    "plan_rate_hz": Param(10.0, "planning rate (the estimation planner moves the targets at this rate), Hz",
                          0.1, 1000.0),
    "distance_weight": Param(0.2, "optimization planner: weight of |C(s_i) − p_i(0)|² relative to k", 0.0, 1e6),
    "estimation_gain": Param(0.5, "estimation planner: λ of −λ J⁺ (f − f_d) per planning step", 1e-6, 1.0),
    "estimation_max_step": Param(0.002, "estimation planner: largest target move per planning step, m",
                                 1e-6, 1.0),
    "broyden": Param(True, "estimation planner: refine the shape Jacobian online (Broyden)"),
    "estimation_rays": Param(0, "estimation planner: radial feature rays from the desired centroid: 0 = one "
                             "through each finger's rest place, N = N evenly spaced", 0, 10000),
    "max_contact_displacement": Param(0.03, "refuse a plan that moves a contact farther than this, m",
                                      1e-6, 10.0),
    "model_stiffness_scale": Param(1.0, "planner/controller model stiffness ÷ the nominal object stiffness",
                                   0.01, 100.0),
    "task_duration_s": Param(10.0, "sim time after which the task is reported complete, s", 0.1, 1e6),
}

_GAINS = FingerGains()  # the finger law's defaults, in one place
CONTROLLER_PARAMS: dict[str, Param] = {
    "control_mode": Param("robust", "pi | pd | robust (PI + robust term) | position (position-based)",
                          choices=MODES),
    "control_rate_hz": Param(100.0, "largest control rate, in the measurements' own time: one answered per 1/rate, Hz",
                             1.0, 10000.0),
    "kp": Param(_GAINS.kp, "position gain, N/m", 0.0, 1e7),
    "ki": Param(_GAINS.ki, "integral gain, N/(m·s)", 0.0, 1e7),
    "kd": Param(_GAINS.kd, "damping gain, N·s/m", 0.0, 1e6),
    "rho": Param(_GAINS.rho, "robust term magnitude, N", 0.0, 1e4),
    "epsilon": Param(_GAINS.epsilon, "robust term boundary layer, m", 1e-9, 1.0),
    "integral_limit": Param(_GAINS.integral_limit, "largest integral contribution, N", 1e-6, 1e5),
    "feedforward": Param(True, "add the model's static contact forces for the desired contacts"),
    "model_stiffness_scale": PLANNER_PARAMS["model_stiffness_scale"],
    "fingers": Param([-1], "finger ids this controller drives ([-1] = all)"),
}


# Controller parameters that take effect while it runs (the node's live parameters), each a FingerGains field.
LIVE_GAINS = ("kp", "ki", "kd", "rho", "epsilon", "integral_limit")


def desired_curve(text: str) -> Curve:
    """The curve the ``desired_shape`` parameter's JSON describes (ConfigError why not)."""
    try:
        spec = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ConfigError(f"desired_shape is not valid JSON: {exc}") from None
    return curve_from_config(spec)


def planner_table(planner_params: Mapping[str, Any]) -> dict[str, Param]:
    """The shape planner's parameters with the chosen planner's own (a plug-in's ``PARAMS``)."""
    name = str(planner_params.get("planner", PLANNER_PARAMS["planner"].default))
    return {**PLANNER_PARAMS, **{k: v for k, v in own_params(name).items() if k not in PLANNER_PARAMS}}


def make_planner(planner_params: Mapping[str, Any], sim_params: Mapping[str, Any]) -> ShapePlanner:
    """The planner ``planner_params["planner"]`` names, built from its checked parameters."""
    p = resolve_table(planner_table(planner_params), planner_params, "shape_planner")
    factory = planner_factory(p.planner)
    return factory(PlannerContext(desired_curve(p["desired_shape"]), p, resolve_sim(sim_params)))


class ContactGuard:
    """The desired contacts a finger controller may act on.

    A finite point per finger, each within ``reach`` (the object's ``finger_reach``) of its
    finger's rest point. A plan that asks for more is garbage or a bug: it is refused whole
    and the fingers keep the last accepted plan (in force mode nothing else would stop them
    chasing it).
    """

    def __init__(self, rest: np.ndarray, reach: float) -> None:
        self.rest = np.asarray(rest, dtype=float)
        self.reach = float(reach)

    def check(self, pts: np.ndarray) -> np.ndarray:
        pts = np.asarray(pts, dtype=float)
        n = len(self.rest)
        if pts.ndim != 2 or pts.shape[1] != 2 or len(pts) < n:
            raise InputError(f"desired contacts: {len(pts)} points for {n} fingers")
        if not np.all(np.isfinite(pts[:n])):
            raise InputError("desired contacts: not all finite")
        far = np.linalg.norm(pts[:n] - self.rest, axis=1)
        k = int(np.argmax(far))
        if far[k] > self.reach:
            raise InputError(f"desired contact of finger {k} is {far[k]:.4g} m from its rest point, beyond "
                             f"finger_reach {self.reach:g} m: plan refused")
        return pts


def contact_guard(sim_params: Mapping[str, Any]) -> ContactGuard:
    """The guard of the object's fingers: their rest points and ``finger_reach``."""
    p = resolve_sim(sim_params)
    mesh = build_mesh({**p, "regions": "[]"})
    return ContactGuard(mesh.points[finger_nodes(p, mesh.n_boundary)], p["finger_reach"])


def make_controller(controller_params: Mapping[str, Any], sim_params: Mapping[str, Any]
                    ) -> tuple[FingerController, list[int], Values]:
    """The finger law, the fingers it drives and its resolved parameters."""
    p = resolve_table(CONTROLLER_PARAMS, controller_params, "finger_controller")
    sim = resolve_sim(sim_params)
    n_all = len(finger_nodes(sim, build_mesh(sim).n_boundary))
    ids = [int(v) for v in p["fingers"]]
    if ids == [-1]:
        ids = list(range(n_all))
    bad = [i for i in ids if not 0 <= i < n_all]
    if bad or len(set(ids)) != len(ids):
        raise ConfigError(f"fingers {ids}: each must be a distinct finger id in 0..{n_all - 1}")
    gains = FingerGains(kp=p["kp"], ki=p["ki"], kd=p["kd"], rho=p["rho"], epsilon=p["epsilon"],
                        force_limit=sim["finger_force_limit"], integral_limit=p["integral_limit"])
    return FingerController(len(ids), gains, p["control_mode"]), ids, p
