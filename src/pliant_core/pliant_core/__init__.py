"""Pliant pure core: algorithms and data contracts with no ROS dependency.

Nothing in this package may import rclpy (tests/core/test_purity.py enforces it), so every
algorithm can be tested, benchmarked and run in experiment mode without a ROS graph.
"""

from __future__ import annotations

__version__ = "0.1.0"
