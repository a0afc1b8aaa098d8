"""Declare ROS parameters from a core parameter table (descriptors with ranges and text)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.node import Node

from pliant_core.deformable.config import Param, check_value


def declare_table(node: Node, table: Mapping[str, Param]) -> dict[str, Any]:
    """Declare every parameter of ``table`` on ``node``; returns their checked values.

    Float parameters accept integers too (``-p dt:=1`` or ``--set x.dt=1`` is not a type
    error): they are declared with dynamic typing and then checked — type, range, choices —
    by the core's own rules, which raise ConfigError naming the parameter and its range.
    """
    values: dict[str, Any] = {}
    for name, p in table.items():
        is_float = isinstance(p.default, float)
        desc = ParameterDescriptor(description=p.description, dynamic_typing=is_float)
        if p.choices:
            desc.additional_constraints = f"one of: {', '.join(p.choices)}"
        if p.lo is not None and p.hi is not None and not isinstance(p.default, bool):
            if isinstance(p.default, int):
                desc.integer_range = [IntegerRange(from_value=int(p.lo), to_value=int(p.hi), step=1)]
            elif isinstance(p.default, float):
                desc.floating_point_range = [FloatingPointRange(from_value=float(p.lo), to_value=float(p.hi),
                                                                step=0.0)]
        values[name] = check_value(name, p, node.declare_parameter(name, p.default, desc).value)
    return values


def load_device(node: Node, kind: str, name: str, params: Mapping[str, Any]) -> Any:
    """Backend ``name`` of device ``kind`` (entry points, see :mod:`pliant_drivers.registry`),
    with its own ``PARAMS`` declared on ``node`` first; ConfigError lists the installed ones."""
    from pliant_drivers.registry import backend_class

    cls = backend_class(kind, name)
    own = {k: v for k, v in (getattr(cls, "PARAMS", None) or {}).items() if not node.has_parameter(k)}
    return cls({**params, **declare_table(node, own)})
