"""Declare ROS parameters from a core parameter table (descriptors with ranges and text).

A parameter is **read-only** while the node runs unless the node names it ``live``: a change
that could not take effect (a rate, a topic layout, the object's mesh) is refused by ROS with
the parameter's name, instead of being accepted and ignored. A live parameter (a controller
gain, a limit) is checked by the same rules as at start — type, range, then the node's own
``apply`` (which may refuse it with a ConfigError) — and then takes effect at once. A refused
value leaves the old one in force, and the setter gets the reason.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, SetParametersResult
from rclpy.node import Node
from rclpy.parameter import Parameter

from pliant_core.errors import ConfigError
from pliant_core.params import Param, Values, check_value

Apply = Callable[[Any], None]  # takes a checked new value into effect (ConfigError: refused)


def declare_table(node: Node, table: Mapping[str, Param], live: Mapping[str, Apply] | None = None
                  ) -> Values:
    """Declare every parameter of ``table`` on ``node``; returns their checked values. Those
    named in ``live`` may be set while the node runs (``apply`` takes the new value into
    effect); the others are read-only.

    Float parameters accept integers too (``-p dt:=1`` or ``--set x.dt=1`` is not a type
    error): they are declared with dynamic typing and then checked — type, range, choices —
    by the core's own rules, which raise ConfigError naming the parameter and its range.
    """
    values: dict[str, Any] = {}
    for name, p in table.items():
        is_float = isinstance(p.default, float)
        desc = ParameterDescriptor(description=p.description, dynamic_typing=is_float,
                                   read_only=not (live and name in live))
        if p.choices:
            desc.additional_constraints = f"one of: {', '.join(p.choices)}"
        if p.lo is not None and p.hi is not None and not isinstance(p.default, bool):
            if isinstance(p.default, int):
                desc.integer_range = [IntegerRange(from_value=int(p.lo), to_value=int(p.hi), step=1)]
            elif isinstance(p.default, float):
                desc.floating_point_range = [FloatingPointRange(from_value=float(p.lo), to_value=float(p.hi),
                                                                step=0.0)]
        values[name] = check_value(name, p, node.declare_parameter(name, p.default, desc).value)
    if live:
        unknown = set(live) - set(table)
        if unknown:
            raise ConfigError(f"live parameter(s) {sorted(unknown)} are not in the table")
        _handlers(node).update({name: (table[name], apply) for name, apply in live.items()})
    return Values(values)


def _handlers(node: Node) -> dict[str, tuple[Param, Apply]]:
    """The node's live parameters, with the one on-set callback that serves them all."""
    handlers: dict[str, tuple[Param, Apply]] | None = getattr(node, "_pliant_live", None)
    if handlers is None:
        handlers = {}
        node._pliant_live = handlers  # type: ignore[attr-defined]
        node.add_on_set_parameters_callback(lambda params: set_live(node, handlers, params))
    return handlers


def set_live(node: Node, handlers: Mapping[str, tuple[Param, Apply]], params: Sequence[Parameter]
             ) -> SetParametersResult:
    """Check every live parameter being set, then apply them; the first refusal refuses the set."""
    checked = []
    for prm in params:
        if prm.name not in handlers:
            continue  # not ours (e.g. use_sim_time) or being declared: ROS's own rules apply
        table_param, apply = handlers[prm.name]
        try:
            checked.append((prm.name, check_value(prm.name, table_param, prm.value), apply))
        except ConfigError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
    for name, value, apply in checked:
        try:
            apply(value)
        except ConfigError as exc:
            return SetParametersResult(successful=False, reason=f"{name}: {exc}")
        except Exception as exc:  # a bug in apply: the set is refused, with a reason, not left unanswered
            node.get_logger().error(f"applying parameter {name} = {value!r} failed: {exc!r}")
            return SetParametersResult(successful=False, reason=f"{name}: not applied ({exc!r})")
        node.get_logger().info(f"parameter {name} set to {value!r}: in effect now")
    return SetParametersResult(successful=True)


def load_device(node: Node, kind: str, name: str, params: Mapping[str, Any]) -> Any:
    """Backend ``name`` of device ``kind`` (entry points, see :mod:`pliant_drivers.registry`),
    with its own ``PARAMS`` declared on ``node`` first; ConfigError lists the installed ones."""
    from pliant_drivers.registry import backend_class

    cls = backend_class(kind, name)
    own = {k: v for k, v in (getattr(cls, "PARAMS", None) or {}).items() if not node.has_parameter(k)}
    return cls({**params, **declare_table(node, own)})
