"""Planar deformable object: mass–spring–damper mesh, dynamics, finger contacts."""

from __future__ import annotations

from pliant_core.deformable.mesh import Mesh, Region, disc_mesh, polygon_mesh
from pliant_core.deformable.model import FingerConfig, ModelConfig, SimState, Simulator

__all__ = [
    "FingerConfig",
    "Mesh",
    "ModelConfig",
    "Region",
    "SimState",
    "Simulator",
    "disc_mesh",
    "polygon_mesh",
]
