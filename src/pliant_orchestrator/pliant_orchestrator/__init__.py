"""Pliant orchestrator: scenario files → node processes, plus the ``pliant`` command line."""

from __future__ import annotations
