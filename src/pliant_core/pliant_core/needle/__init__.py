"""Steering a flexible bevel-tip needle: kinematics, devices, EKF, control."""

from __future__ import annotations
