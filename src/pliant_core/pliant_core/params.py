"""Parameter tables: each parameter's default, range, choices and one-clause meaning.

The nodes declare their ROS parameters from these tables (with ranges, descriptions and
which ones are live), the orchestrator checks a scenario against them before any node
starts, the experiment mode resolves the same values, and the parameter tables of pliant_nodes' README are
generated from them. A plug-in (a driver backend, a shape planner) declares its own table of
the same :class:`Param`.
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from typing import Any, NoReturn

from pliant_core.errors import ConfigError

__all__ = ["Param", "Values", "check_value", "resolve_table"]


@dataclass(frozen=True)
class Param:
    """One parameter: its default (whose type is the parameter's), meaning and bounds.

    ``description`` is one clause ending in the unit; ``lo`` / ``hi`` bound a number,
    ``choices`` a string.
    """

    default: Any
    description: str
    lo: float | None = None
    hi: float | None = None
    choices: tuple[str, ...] = ()


class Values(Mapping[str, Any]):
    """A table's checked values, read-only: by attribute (``p.kp``) or by name (``p["kp"]``).

    Each value already has its parameter's type (a float parameter given as 1 is 1.0), so a
    reader needs no cast. A live parameter's new value reaches the code that uses it through
    its ``apply`` callback, never by writing here; :meth:`with_values` gives a changed copy.
    """

    __slots__ = ("_values",)

    def __init__(self, values: Mapping[str, Any]) -> None:
        object.__setattr__(self, "_values", dict(values))

    def __getitem__(self, name: str) -> Any:
        return self._values[name]

    def __iter__(self) -> Iterator[str]:
        return iter(self._values)

    def __len__(self) -> int:
        return len(self._values)

    def __getattr__(self, name: str) -> Any:
        try:
            return self._values[name]
        except KeyError:
            raise AttributeError(f"no parameter {name!r}; known: {', '.join(self._values)}") from None

    def __setattr__(self, name: str, value: Any) -> NoReturn:
        raise AttributeError(f"parameter values are read-only (setting {name!r})")

    def __repr__(self) -> str:
        return f"Values({self._values!r})"

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Mapping) and dict(self.items()) == dict(other.items())

    __hash__ = None  # type: ignore[assignment]

    def with_values(self, more: Mapping[str, Any]) -> Values:
        """A copy with ``more``'s values added or replacing these (not checked again)."""
        return Values({**self._values, **more})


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


def resolve_table(table: Mapping[str, Param], params: Mapping[str, Any], what: str) -> Values:
    """Defaults of ``table`` overlaid with ``params``; unknown names and bad values raise ConfigError."""
    unknown = set(params) - set(table)
    if unknown:
        raise ConfigError(f"unknown {what} parameter(s) {sorted(unknown)}; known: {', '.join(table)}")
    out = {k: list(p.default) if isinstance(p.default, list) else p.default for k, p in table.items()}
    for k, v in params.items():
        out[k] = check_value(k, table[k], v)
    return Values(out)
