"""Steering a flexible bevel-tip needle (SPEC §4): kinematics, devices, EKF, control."""

from __future__ import annotations
