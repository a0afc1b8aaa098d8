"""Example Pliant tracker backend (see csv_tracker)."""

from __future__ import annotations
