"""Moving a target point inside the object with three pushing fingers.

Optimal contact locations, push-only force allocation, PI and passivity-based control.
"""

from __future__ import annotations
