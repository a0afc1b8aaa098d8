"""Shared test set-up: the graph harness fixtures and the project paths."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

pytest_plugins = ["pliant_orchestrator.testing"]

ROOT = Path(__file__).resolve().parents[1]
os.environ.setdefault("PLIANT_ROOT", str(ROOT))


@pytest.fixture
def root() -> Path:
    return ROOT
