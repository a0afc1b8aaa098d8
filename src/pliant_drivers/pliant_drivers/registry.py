"""Backends by name, from the Python entry points of every installed package."""

from __future__ import annotations

from collections.abc import Mapping
from importlib.metadata import entry_points
from typing import Any

from pliant_core.errors import ConfigError

KINDS = ("tracker", "needle_actuator", "finger")


def group(kind: str) -> str:
    """The entry-point group of device ``kind``'s backends."""
    return f"pliant.drivers.{kind}"


def installed(kind: str) -> list[str]:
    """The names of the installed backends of device ``kind``, sorted."""
    return sorted({ep.name for ep in entry_points(group=group(kind))})


def backend_class(kind: str, name: str) -> Any:
    """The class of backend ``name`` of device ``kind``.

    A class may declare ``PARAMS`` (name → Param), which the driver node declares as ROS
    parameters before building it.

    Raises:
        ConfigError: an unknown kind or name (listing the installed ones), or a package that
            fails to load.
    """
    if kind not in KINDS:
        raise ConfigError(f"unknown device kind {kind!r}; kinds: {', '.join(KINDS)}")
    found = [ep for ep in entry_points(group=group(kind)) if ep.name == name]
    if not found:
        names = installed(kind)
        raise ConfigError(f"unknown {kind} backend {name!r}; installed: {', '.join(names) or 'none'} "
                          f"(entry-point group {group(kind)})")
    try:
        return found[0].load()
    except Exception as exc:  # a third-party package that fails to import: say which
        raise ConfigError(f"{kind} backend {name!r} ({found[0].value}) cannot be loaded: {exc}") from None


def load(kind: str, name: str, params: Mapping[str, Any]) -> Any:
    """An instance of backend ``name`` of device ``kind`` built with ``params``."""
    return backend_class(kind, name)(params)
