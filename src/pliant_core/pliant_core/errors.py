"""Error classes of the pure core.

Each error subclasses a built-in so callers may catch either the specific Pliant class or
the usual built-in (``ValueError`` for bad configuration or input).
"""

from __future__ import annotations


class PliantError(Exception):
    """Base class of every error raised by Pliant."""


class ConfigError(PliantError, ValueError):
    """A configuration value is missing, of the wrong type or outside its allowed range."""


class ContractError(ConfigError):
    """The interface contract (msg_definitions/contract.yaml) is malformed."""


class InputError(PliantError, ValueError):
    """A runtime input (command, measurement) is NaN, of the wrong size or out of range."""


class StabilityError(PliantError, ValueError):
    """An integration step would be numerically unstable."""


class PlanningError(PliantError, RuntimeError):
    """A planner could not produce a plan (infeasible problem, solver failure)."""
