"""Shape control of a planar deformable object: desired curves, correspondence,
optimization- and estimation-based planners, finger control and metrics."""

from __future__ import annotations
