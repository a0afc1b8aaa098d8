"""What the live view draws, per task, as plain geometry (no ROS).

The ``task_markers`` node turns each :class:`Glyph` into a ``visualization_msgs/Marker``.

Every glyph is in the world frame, in metres; planar tasks sit at z = 0. A glyph keeps its
namespace and id from one update to the next, so a viewer replaces it instead of adding
another. Colours are RGBA in 0–1.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pliant_core.errors import InputError
from pliant_core.rotations import quaternion_from_matrix

FloatArray = NDArray[np.float64]
Kind = Literal["line_strip", "line_list", "sphere_list", "sphere", "arrow"]
RGBA = tuple[float, float, float, float]

# One colour per thing shown, the same in every task.
COLOURS: dict[str, RGBA] = {
    "object": (0.10, 0.40, 0.90, 1.0),
    "desired": (0.10, 0.75, 0.25, 0.9),
    "contact": (0.95, 0.65, 0.05, 1.0),
    "finger": (0.90, 0.30, 0.10, 1.0),
    "force": (0.85, 0.10, 0.55, 1.0),
    "target": (0.10, 0.80, 0.20, 1.0),
    "goal": (0.95, 0.85, 0.10, 1.0),
    "truth": (0.20, 0.20, 0.20, 1.0),
    "measured": (0.95, 0.45, 0.10, 0.8),
    "estimate": (0.15, 0.45, 0.95, 1.0),
    "covariance": (0.15, 0.45, 0.95, 0.25),
}
IDENTITY = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0)  # position x, y, z, orientation x, y, z, w


@dataclass(frozen=True)
class Glyph:
    """One marker.

    ``points`` (n, 3) for lists and strips, (2, 3) start → end for an arrow;
    a sphere is placed by ``pose`` and sized by ``scale`` (its three diameters). For lines
    ``scale[0]`` is the line width; for an arrow (shaft diameter, head diameter, head length).
    """

    ns: str
    id: int
    kind: Kind
    scale: tuple[float, float, float]
    rgba: RGBA
    points: FloatArray = field(default_factory=lambda: np.zeros((0, 3)))
    pose: tuple[float, float, float, float, float, float, float] = IDENTITY


def as_points(values: ArrayLike, what: str) -> FloatArray:
    """(n, 2) or (n, 3) finite values → (n, 3) points (z = 0 for planar ones)."""
    a = np.asarray(values, dtype=float)
    if a.ndim == 1 and a.size in (2, 3):
        a = a.reshape(1, -1)
    if a.ndim != 2 or a.shape[1] not in (2, 3):
        raise InputError(f"{what}: expected points of 2 or 3 coordinates, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise InputError(f"{what}: every coordinate must be finite")
    return a if a.shape[1] == 3 else np.column_stack([a, np.zeros(len(a))])


class Trail:
    """The last ``max_points`` positions of something moving.

    One is kept per ``min_step`` metres of travel (a still point adds nothing).
    """

    def __init__(self, max_points: int = 500, min_step: float = 1e-4) -> None:
        if max_points < 2:
            raise InputError(f"trail max_points must be at least 2, got {max_points}")
        if not (min_step >= 0 and math.isfinite(min_step)):
            raise InputError(f"trail min_step must be a finite length ≥ 0 m, got {min_step}")
        self.min_step = float(min_step)
        self._points: deque[tuple[float, float, float]] = deque(maxlen=int(max_points))

    def add(self, point: ArrayLike) -> None:
        """Take the newest position (kept if it moved ``min_step`` since the last kept)."""
        p = as_points(point, "trail point")[0]
        if self._points and float(np.linalg.norm(p - np.asarray(self._points[-1]))) < self.min_step:
            return
        self._points.append((float(p[0]), float(p[1]), float(p[2])))

    def clear(self) -> None:
        """Forget every position."""
        self._points.clear()

    def points(self) -> FloatArray:
        """The kept positions, oldest first, (n, 3) m."""
        return np.array(self._points, dtype=float).reshape(-1, 3)

    def __len__(self) -> int:
        return len(self._points)


def covariance_ellipsoid(cov: ArrayLike, sigma: float = 3.0) -> tuple[tuple[float, float, float],
                                                                     tuple[float, float, float, float]]:
    """The ``sigma``-σ ellipsoid of a 3 × 3 position covariance.

    Its three diameters (m) along the principal axes, and the rotation (quaternion x, y, z,
    w) taking the x, y, z axes onto those axes. A covariance that is not symmetric positive
    semi-definite is refused.
    """
    c = np.asarray(cov, dtype=float)
    if c.shape != (3, 3) or not np.all(np.isfinite(c)):
        raise InputError(f"covariance: expected a finite 3 × 3 matrix, got shape {c.shape}")
    if not np.allclose(c, c.T, rtol=1e-6, atol=1e-15):
        raise InputError("covariance: the matrix is not symmetric")
    values, vectors = np.linalg.eigh(0.5 * (c + c.T))
    if values[0] < -1e-12 * max(1.0, float(abs(values[-1]))):
        raise InputError(f"covariance: not positive semi-definite (eigenvalue {values[0]:.3g})")
    if np.linalg.det(vectors) < 0:
        vectors[:, 0] = -vectors[:, 0]  # a proper rotation
    diameters = 2.0 * sigma * np.sqrt(np.clip(values, 0.0, None))
    return (float(diameters[0]), float(diameters[1]), float(diameters[2])), quaternion_from_matrix(vectors)


def _closed(points: FloatArray) -> FloatArray:
    return np.vstack([points, points[:1]]) if len(points) else points


def _spheres(ns: str, gid: int, points: FloatArray, diameter: float, colour: str) -> Glyph:
    return Glyph(ns, gid, "sphere_list", (diameter, diameter, diameter), COLOURS[colour], points)


def _strip(ns: str, points: FloatArray, width: float, colour: str) -> Glyph:
    return Glyph(ns, 0, "line_strip", (width, 0, 0), COLOURS[colour], points)


def _anchored(vectors: ArrayLike, anchors: FloatArray, what: str, of: str) -> FloatArray:
    """``vectors`` as points, one per anchor (InputError naming both otherwise)."""
    v = as_points(vectors, what)
    if len(v) != len(anchors):
        raise InputError(f"{what}: {len(v)} for {len(anchors)} {of}")
    return v


def _arrows(ns: str, starts: FloatArray, vectors: FloatArray, width: float, colour: str,
            min_length: float) -> list[Glyph]:
    """One arrow per start point (ids 0, 1, …).

    An arrow shorter than ``min_length`` is drawn as a zero-length one, so that a viewer
    removes the old one.
    """
    out = []
    for i, (s, v) in enumerate(zip(starts, vectors, strict=True)):
        end = s + v if float(np.linalg.norm(v)) >= min_length else s
        out.append(Glyph(ns, i, "arrow", (width, 2.5 * width, 3.0 * width), COLOURS[colour], np.vstack([s, end])))
    return out


def shape_scene(boundary: ArrayLike | None, desired_curve: ArrayLike | None = None,
                desired_contacts: ArrayLike | None = None, fingers: ArrayLike | None = None,
                forces: ArrayLike | None = None, *, force_scale: float = 0.005) -> list[Glyph]:
    """The shape-control scene.

    The object's outline, the desired curve, the desired contact points, the fingers and
    their forces on the object (arrows of ``force_scale`` m per N).
    """
    out: list[Glyph] = []
    if boundary is not None:
        out.append(_strip("object", _closed(as_points(boundary, "boundary")), 0.001, "object"))
    if desired_curve is not None:
        out.append(_strip("desired_shape", _closed(as_points(desired_curve, "desired curve")), 0.0008, "desired"))
    if desired_contacts is not None:
        out.append(_spheres("desired_contacts", 0, as_points(desired_contacts, "desired contacts"), 0.003, "desired"))
    if fingers is not None:
        f = as_points(fingers, "fingers")
        out.append(_spheres("fingers", 0, f, 0.004, "finger"))
        if forces is not None:
            v = _anchored(forces, f, "finger forces", "fingers")
            out.extend(_arrows("finger_forces", f, v * force_scale, 0.0008, "force", 1e-5))
    return out


def target_scene(target: ArrayLike | None, path: ArrayLike | None = None, goal: ArrayLike | None = None,
                 reference: ArrayLike | None = None, contacts: ArrayLike | None = None,
                 directions: ArrayLike | None = None, *, push_length: float = 0.01) -> list[Glyph]:
    """The target-point scene.

    The target point and its path, the goal, the moving reference, the contacts and their
    push directions (arrows ``push_length`` m long).
    """
    out: list[Glyph] = []
    if target is not None:
        out.append(_spheres("target_point", 0, as_points(target, "target point"), 0.003, "target"))
    if path is not None and len(np.asarray(path)) >= 2:
        out.append(_strip("target_path", as_points(path, "target path"), 0.0005, "target"))
    if goal is not None:
        out.append(_spheres("goal", 0, as_points(goal, "goal"), 0.004, "goal"))
    if reference is not None:
        out.append(_spheres("reference", 0, as_points(reference, "reference"), 0.002, "desired"))
    if contacts is not None:
        c = as_points(contacts, "contacts")
        out.append(_spheres("contacts", 0, c, 0.004, "contact"))
        if directions is not None:
            d = _anchored(directions, c, "push directions", "contacts")
            norms = np.linalg.norm(d, axis=1, keepdims=True)
            unit = np.divide(d, norms, out=np.zeros_like(d), where=norms > 0)
            out.extend(_arrows("push_directions", c, unit * push_length, 0.0008, "contact", 1e-9))
    return out


def needle_scene(tips: Mapping[str, ArrayLike | None], trails: Mapping[str, ArrayLike] | None = None,
                 target: ArrayLike | None = None, covariance: ArrayLike | None = None, *,
                 sigma: float = 3.0) -> list[Glyph]:
    """The needle-steering scene.

    The true, measured and estimated tip (``tips`` keys ``truth``, ``measured``,
    ``estimate``; any may be None), their paths, the target, and the ``sigma``-σ ellipsoid of
    the estimate's position covariance about the estimate.
    """
    out: list[Glyph] = []
    for key in ("truth", "measured", "estimate"):
        tip = tips.get(key)
        if tip is not None:
            out.append(_spheres(f"tip_{key}", 0, as_points(tip, f"{key} tip"), 0.0015, key))
        trail = (trails or {}).get(key)
        if trail is not None and len(np.asarray(trail)) >= 2:
            out.append(_strip(f"path_{key}", as_points(trail, f"{key} path"), 0.0004, key))
    if target is not None:
        out.append(_spheres("needle_target", 0, as_points(target, "needle target"), 0.003, "goal"))
    estimate = tips.get("estimate")
    if covariance is not None and estimate is not None:
        centre = as_points(estimate, "estimate")[0]
        diameters, q = covariance_ellipsoid(covariance, sigma)
        floor = 1e-5  # a viewer hides a zero-size sphere: keep a degenerate axis visible
        out.append(Glyph("estimate_covariance", 0, "sphere", tuple(max(d, floor) for d in diameters),  # type: ignore[arg-type]
                         COLOURS["covariance"], pose=(float(centre[0]), float(centre[1]), float(centre[2]), *q)))
    return out



# The numbers the live view plots beside the markers (``viz/task_values``), per task, in order.
TASK_VALUES: dict[str, tuple[str, ...]] = {
    "shape": (),
    "target": ("target_to_goal_m", "target_to_reference_m"),
    "needle": ("estimate_to_target_m", "truth_to_target_m", "estimate_error_m", "nees"),
}


def _distance(a: ArrayLike | None, b: ArrayLike | None) -> float:
    if a is None or b is None:
        return math.nan
    return float(np.linalg.norm(np.asarray(a, dtype=float) - np.asarray(b, dtype=float)))


def target_values(target: ArrayLike | None, goal: ArrayLike | None, reference: ArrayLike | None) -> list[float]:
    """``TASK_VALUES["target"]``: NaN where an input is not known yet."""
    return [_distance(target, goal), _distance(target, reference)]


def needle_values(truth: FloatArray | None, estimate: FloatArray | None, covariance: FloatArray | None,
                  target: ArrayLike | None) -> list[float]:
    """``TASK_VALUES["needle"]`` from the poses, the estimate's covariance and the target.

    Poses 4 × 4 (truth: simulation only), the covariance 6 × 6 (position, then rotation). The
    NEES is that of the pose
    (6 degrees of freedom: its mean is 6 for a consistent filter).
    """
    from pliant_core.needle.ekf import nees

    est = None if estimate is None else estimate[:3, 3]
    tru = None if truth is None else truth[:3, 3]
    value = math.nan
    if truth is not None and estimate is not None and covariance is not None:
        try:
            value = nees(truth, estimate, covariance)
        except np.linalg.LinAlgError:  # a singular covariance: no NEES to show
            value = math.nan
    return [_distance(est, target), _distance(tru, target), _distance(est, tru), value]
