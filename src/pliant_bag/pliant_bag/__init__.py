"""Pliant bag tools: record and replay rosbag2 bags (MCAP or sqlite3) through rosbags."""

from __future__ import annotations
