"""Finger backend ``sim``: free planar fingers (no object) — point masses with a position
servo or a force input, viscous friction, a force limit. Parameters read: n_fingers,
finger_radius (fingers start evenly on this circle), finger_mass, finger_servo_kp,
finger_servo_kd, finger_friction, finger_force_limit."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, ClassVar

import numpy as np
from numpy.typing import NDArray

from pliant_core.params import Param
from pliant_drivers.interfaces import FingerReading

FloatArray = NDArray[np.float64]


class SimFingers:
    PARAMS: ClassVar[dict[str, Param]] = {
        "finger_radius": Param(0.05, "sim: the fingers start evenly on a circle of this radius, m", 1e-4, 10.0),
        "finger_mass": Param(0.05, "sim: finger mass, kg", 1e-6, 100.0),
        "finger_servo_kp": Param(100.0, "sim: position servo stiffness, N/m", 0.0, 1e7),
        "finger_servo_kd": Param(4.0, "sim: position servo damping, N·s/m", 0.0, 1e5),
        "finger_friction": Param(0.5, "sim: viscous friction, N·s/m", 0.0, 1e5),
    }

    def __init__(self, params: Mapping[str, Any]) -> None:
        self.n_fingers = int(params.get("n_fingers", 3))
        r = float(params.get("finger_radius", 0.05))
        a = 2 * np.pi * np.arange(self.n_fingers) / max(self.n_fingers, 1)
        self.x = np.stack([r * np.cos(a), r * np.sin(a)], axis=1)
        self.v = np.zeros_like(self.x)
        self.target = self.x.copy()
        self.force_cmd = np.zeros_like(self.x)
        self.force_mode = np.zeros(self.n_fingers, dtype=bool)
        self.m = float(params.get("finger_mass", 0.05))
        self.kp = float(params.get("finger_servo_kp", 100.0))
        self.kd = float(params.get("finger_servo_kd", 4.0))
        self.c = float(params.get("finger_friction", 0.5))
        self.fmax = float(params.get("finger_force_limit", 10.0))
        self.applied = np.zeros_like(self.x)
        self.enabled = False

    def enable(self) -> None:
        self.enabled = True

    def command(self, fingers: list[int], values: FloatArray, mode: str) -> None:
        ids = np.asarray(fingers, dtype=int)
        if mode == "position":
            self.target[ids] = values
            self.force_mode[ids] = False
        else:
            self.force_cmd[ids] = values
            self.force_mode[ids] = True

    def step(self, dt: float) -> FingerReading:
        if self.enabled:
            servo = self.kp * (self.target - self.x) - self.kd * self.v
            f = np.where(self.force_mode[:, None], self.force_cmd, servo)
            mag = np.linalg.norm(f, axis=1, keepdims=True)
            f = f * np.minimum(1.0, self.fmax / np.maximum(mag, 1e-12))
            self.applied = f
            self.v = self.v + dt * (f - self.c * self.v) / self.m
            self.x = self.x + dt * self.v
        return FingerReading(self.x.copy(), self.v.copy(), np.zeros_like(self.x))

    def hold(self) -> None:
        self.target = self.x.copy()
        self.force_mode[:] = False

    def close(self) -> None:
        self.enabled = False
