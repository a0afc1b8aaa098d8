"""Declare ROS parameters from a core parameter table (descriptors with ranges and text)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.node import Node

from pliant_core.deformable.config import Param


def declare_table(node: Node, table: Mapping[str, Param]) -> dict[str, Any]:
    """Declare every parameter of ``table`` on ``node``; returns their values."""
    values: dict[str, Any] = {}
    for name, p in table.items():
        desc = ParameterDescriptor(description=p.description)
        if p.choices:
            desc.additional_constraints = f"one of: {', '.join(p.choices)}"
        if p.lo is not None and p.hi is not None and not isinstance(p.default, bool):
            if isinstance(p.default, int):
                desc.integer_range = [IntegerRange(from_value=int(p.lo), to_value=int(p.hi), step=1)]
            elif isinstance(p.default, float):
                desc.floating_point_range = [FloatingPointRange(from_value=float(p.lo), to_value=float(p.hi),
                                                                step=0.0)]
        values[name] = node.declare_parameter(name, p.default, desc).value
    return values
