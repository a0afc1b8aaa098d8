"""Shape control of a planar deformable object.

Desired curves, correspondence, optimization- and estimation-based planners, finger control
and metrics.
"""

from __future__ import annotations
