"""Errors of the orchestrator."""

from __future__ import annotations

from pliant_core.errors import ConfigError, PliantError


class ScenarioError(ConfigError):
    """A scenario file is malformed or names something that does not exist."""


class LaunchError(PliantError, RuntimeError):
    """The graph could not be brought up (a node did not start or never became ready)."""


class DomainBusyError(LaunchError):
    """Nodes of the scenario's names already run on its domain (another run): exit 2."""
