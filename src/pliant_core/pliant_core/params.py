"""Parameter tables: each parameter's default, range, choices and one-clause meaning.

The nodes declare their ROS parameters from these tables (with ranges, descriptions and
which ones are live), the orchestrator checks a scenario against them before any node
starts, the experiment mode resolves the same values, and the README's parameter tables are
generated from them. A plug-in (a driver backend, a shape planner) declares its own table of
the same :class:`Param`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from pliant_core.errors import ConfigError

__all__ = ["Param", "check_value", "resolve_table"]


@dataclass(frozen=True)
class Param:
    default: Any
    description: str
    lo: float | None = None
    hi: float | None = None
    choices: tuple[str, ...] = ()


def check_value(name: str, p: Param, value: Any) -> Any:
    """``value`` checked against parameter ``p``'s type, range and choices (ConfigError names it)."""
    d = p.default
    if isinstance(d, bool):
        if not isinstance(value, bool):
            raise ConfigError(f"{name} must be true or false, got {value!r}")
        return value
    if isinstance(d, int):
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{name} must be an integer, got {value!r}")
    elif isinstance(d, float):
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise ConfigError(f"{name} must be a finite number, got {value!r}")
        value = float(value)
    elif isinstance(d, str):
        if not isinstance(value, str):
            raise ConfigError(f"{name} must be a string, got {value!r}")
        if p.choices and value not in p.choices:
            raise ConfigError(f"{name} must be one of {p.choices}, got {value!r}")
        return value
    elif isinstance(d, list):
        if not isinstance(value, (list, tuple)) or not all(
            isinstance(v, (int, float)) and not isinstance(v, bool) for v in value
        ):
            raise ConfigError(f"{name} must be a list of numbers, got {value!r}")
        return list(value)
    if (p.lo is not None and value < p.lo) or (p.hi is not None and value > p.hi):
        raise ConfigError(f"{name} = {value!r} is outside its range [{p.lo:g}, {p.hi:g}]")
    return value


def resolve_table(table: Mapping[str, Param], params: Mapping[str, Any], what: str) -> dict[str, Any]:
    """Defaults of ``table`` overlaid with ``params``; unknown names and bad values raise ConfigError."""
    unknown = set(params) - set(table)
    if unknown:
        raise ConfigError(f"unknown {what} parameter(s) {sorted(unknown)}; known: {', '.join(table)}")
    out = {k: p.default for k, p in table.items()}
    for k, v in params.items():
        out[k] = check_value(k, table[k], v)
    return out
