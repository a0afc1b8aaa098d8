"""The simulator's flat parameter set (the same keys as the node's ROS parameters).

One table gives each parameter's default, range and meaning; the node declares its ROS
parameters from it, the experiment mode reads the same YAML, and :func:`build_simulator`
turns a (partial) mapping into a :class:`Simulator`, refusing unknown keys and bad values.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from typing import Any

import numpy as np

from pliant_core.deformable.mesh import Mesh, Region, disc_mesh, polygon_mesh
from pliant_core.deformable.model import FingerConfig, ModelConfig, Simulator
from pliant_core.errors import ConfigError
from pliant_core.params import Param, Values, resolve_table

SIM_PARAMS: dict[str, Param] = {
    # object
    "radius": Param(0.05, "disc radius, m (when outline is empty)", 1e-3, 10.0),
    "n_boundary": Param(36, "boundary points (even for a disc)", 6, 2000),
    "rings": Param(0, "rings of the disc mesh including the boundary (0 = about n_boundary / 2π)", 0, 500),
    "outline": Param([0.0], "closed polygon outline [x0, y0, x1, y1, …] m; [0.0] or [] = use the disc"),
    "diagonals": Param(False, "add shear springs across neighbouring triangles"),
    "regions": Param("[]", "JSON list of regions with their own stiffness/damping scale, e.g. "
                     '[{"kind": "circle", "centre": [0.01, 0], "radius": 0.015, "stiffness_scale": 5}]'),
    "stiffness": Param(50.0, "spring stiffness, N/m", 1e-6, 1e7),
    "damping": Param(0.1, "spring dashpot, N·s/m", 0.0, 1e5),
    "total_mass": Param(0.5, "object mass, kg", 1e-6, 1e4),
    "ground_damping": Param(0.05, "damping to the support per point, N·s/m", 0.0, 1e5),
    "maxwell_stiffness": Param(0.0, "rheological (Maxwell) branch stiffness, N/m (0 = none)", 0.0, 1e7),
    "maxwell_damping": Param(1.0, "rheological branch dashpot, N·s/m", 1e-9, 1e7),
    "dt": Param(4e-3, "integration step, s", 1e-7, 0.1),
    "integrator": Param("semi_implicit", "semi_implicit | implicit", choices=("semi_implicit", "implicit")),
    # fingers
    "n_fingers": Param(36, "fingers evenly spaced on the boundary (ignored when finger_nodes is set)", 0, 2000),
    "finger_nodes": Param([-1], "explicit boundary indices of the fingers ([-1] = evenly spaced)"),
    "finger_mode": Param("attached", "attached | pushing", choices=("attached", "pushing")),
    "finger_mass": Param(0.05, "finger mass, kg", 1e-6, 100.0),
    "finger_force_limit": Param(10.0, "finger actuator force limit, N", 1e-6, 1e5),
    "finger_speed_limit": Param(0.2, "finger speed limit, m/s", 1e-6, 100.0),
    "finger_servo_kp": Param(100.0, "finger position servo stiffness, N/m", 0.0, 1e7),
    "finger_servo_kd": Param(4.0, "finger position servo damping, N·s/m", 0.0, 1e5),
    "finger_friction": Param(0.5, "finger viscous friction, N·s/m", 0.0, 1e5),
    "finger_reach": Param(0.1, "farthest position target from the finger's rest point, m", 1e-6, 100.0),
    "finger_contact_stiffness": Param(300.0, "pushing contact stiffness, N/m", 1e-6, 1e8),
    "finger_contact_damping": Param(0.5, "pushing contact damping, N·s/m", 0.0, 1e5),
    "finger_gap": Param(0.0, "initial gap of pushing fingers outside the boundary, m", 0.0, 1.0),
    "command_timeout_s": Param(0.5, "hold position when no command came for this long, s (0 = never)", 0.0, 3600.0),
    # target point
    "target_point": Param([0.0, 0.0], "internal point tracked barycentrically [x, y] m ([] = none)"),
}


def resolve(params: Mapping[str, Any]) -> Values:
    """Simulator parameters: defaults overlaid with ``params``."""
    return resolve_table(SIM_PARAMS, params, "simulator")


def parse_regions(text: str) -> tuple[Region, ...]:
    """The stiffness regions of the ``regions`` parameter (a JSON list; "" for none)."""
    try:
        raw = json.loads(text) if text.strip() else []
    except json.JSONDecodeError as exc:
        raise ConfigError(f"regions is not valid JSON: {exc}") from None
    if not isinstance(raw, list):
        raise ConfigError("regions must be a JSON list of objects")
    regions = []
    for i, r in enumerate(raw):
        if not isinstance(r, dict):
            raise ConfigError(f"regions[{i}] must be an object")
        try:
            kw = dict(r)
            for key in ("centre", "normal"):
                if key in kw:
                    kw[key] = tuple(kw[key])
            if "vertices" in kw:
                kw["vertices"] = tuple(tuple(v) for v in kw["vertices"])
            regions.append(Region(**kw))
        except TypeError as exc:
            raise ConfigError(f"regions[{i}]: {exc}") from None
        except ConfigError as exc:
            raise ConfigError(f"regions[{i}]: {exc}") from None
    return tuple(regions)


def build_mesh(p: Mapping[str, Any]) -> Mesh:
    """The object's mass-spring mesh from its resolved simulator parameters."""
    regions = parse_regions(p["regions"])
    outline = [float(v) for v in p["outline"]]
    if len(outline) > 1:
        if len(outline) % 2:
            raise ConfigError(f"outline must hold x, y pairs; got {len(outline)} numbers")
        return polygon_mesh(np.asarray(outline).reshape(-1, 2), p["n_boundary"], diagonals=p["diagonals"],
                            regions=regions)
    return disc_mesh(p["radius"], p["n_boundary"], p["rings"] or None, diagonals=p["diagonals"], regions=regions)


def finger_nodes(p: Mapping[str, Any], n_boundary: int) -> list[int]:
    """The boundary points the fingers hold: ``finger_nodes``, or ``n_fingers`` spread evenly."""
    nodes = [int(v) for v in p["finger_nodes"]]
    if nodes and nodes != [-1]:
        bad = [n for n in nodes if not 0 <= n < n_boundary]
        if bad:
            raise ConfigError(f"finger_nodes {bad} are not boundary indices 0..{n_boundary - 1}")
        return nodes
    nf = p["n_fingers"]
    if nf > n_boundary:
        raise ConfigError(f"n_fingers = {nf} exceeds the {n_boundary} boundary points")
    return [round(k * n_boundary / nf) % n_boundary for k in range(nf)] if nf else []


def build_simulator(params: Mapping[str, Any]) -> Simulator:
    """The simulator of the object and fingers that ``params`` describe (checked)."""
    p = resolve(params)
    mesh = build_mesh(p)
    model = ModelConfig(
        stiffness=p["stiffness"], damping=p["damping"], total_mass=p["total_mass"],
        ground_damping=p["ground_damping"], maxwell_stiffness=p["maxwell_stiffness"],
        maxwell_damping=p["maxwell_damping"], dt=p["dt"], integrator=p["integrator"],
    )
    fingers = [
        FingerConfig(
            node=n, mode=p["finger_mode"], mass=p["finger_mass"], contact_stiffness=p["finger_contact_stiffness"],
            contact_damping=p["finger_contact_damping"], force_limit=p["finger_force_limit"],
            speed_limit=p["finger_speed_limit"], servo_kp=p["finger_servo_kp"], servo_kd=p["finger_servo_kd"],
            friction=p["finger_friction"], reach=p["finger_reach"], gap=p["finger_gap"],
        )
        for n in finger_nodes(p, mesh.n_boundary)
    ]
    target = [float(v) for v in p["target_point"]]
    if target and len(target) != 2:
        raise ConfigError(f"target_point must be [x, y] or [], got {target}")
    return Simulator(mesh, model, fingers, target_point=(target[0], target[1]) if target else None,
                     command_timeout_s=p["command_timeout_s"])


def replace_fingers(sim: Simulator, params: Mapping[str, Any], nodes: list[int]) -> Simulator:
    """A simulator of the same object with its fingers at boundary points ``nodes`` instead.

    E.g. pushing fingers placed at planned contacts. It continues from ``sim``'s object state
    and time: the fingers start at their nodes' current positions (less the configured gap),
    at rest, holding there until their first command.
    """
    p = resolve(params)
    if len(set(nodes)) != len(nodes):
        raise ConfigError(f"finger placement {nodes}: the boundary points must be distinct")
    new = build_simulator({**p, "finger_nodes": list(nodes) if nodes else [], "n_fingers": len(nodes)})
    if new.n != sim.n:
        raise ConfigError("replace_fingers: the parameters describe another object than the simulator's")
    s, o = new.state, sim.state
    s.t = o.t
    s.xv[:, : new.n] = o.xv[:, : sim.n]
    s.q[:] = o.q
    pushing = new.push
    if pushing.size:
        gaps = np.array([new.fingers[k].gap for k in pushing])
        s.xv[:2, new.n:] = (s.xv[:2, new.contact_nodes[pushing]].T - gaps[:, None] * new.normals[pushing]).T
        s.xv[2:, new.n:] = 0.0
    s.last_command_t[:] = o.t
    s.inputs[:] = s.x[new.fp]  # hold where placed until the first command
    new.reset_inputs()
    return new
