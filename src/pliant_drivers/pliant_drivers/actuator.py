"""Needle actuator backend ``sim``: the needle in tissue (bevel-tip kinematics with its true
curvature, which the controller does not know). Parameters read: entry_position,
entry_orientation, true_curvature."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
from numpy.typing import NDArray

from pliant_core.needle.kinematics import step_pose
from pliant_core.needle.task import ACTUATOR_PARAMS, entry_pose
from pliant_core.params import resolve_table
from pliant_drivers.interfaces import ActuatorReading

FloatArray = NDArray[np.float64]


class SimNeedleActuator:
    def __init__(self, params: Mapping[str, Any]) -> None:
        known = {k: v for k, v in params.items() if k in ACTUATOR_PARAMS}
        p = resolve_table(ACTUATOR_PARAMS, known, "needle actuator backend sim")
        self.g = entry_pose(p)
        self.kappa = p.true_curvature
        self.insertion = 0.0
        self.rotation = 0.0
        self.enabled = False

    def enable(self) -> None:
        self.enabled = True

    def drive(self, insertion_speed: float, rotation_speed: float, dt: float) -> ActuatorReading:
        if not self.enabled:
            insertion_speed = rotation_speed = 0.0
        self.g = step_pose(self.g, insertion_speed, rotation_speed, self.kappa, dt)
        self.insertion += insertion_speed * dt
        self.rotation += rotation_speed * dt
        return ActuatorReading(self.insertion, self.rotation, insertion_speed, rotation_speed)

    def stop(self) -> None:
        pass  # a simulated stage stops when it is driven at zero speed

    def close(self) -> None:
        self.enabled = False

    def tip_pose(self) -> FloatArray | None:
        return self.g
