"""Meshes of a planar object: boundary points first (where fingers act), then internal points.

A disc is meshed in concentric rings joined ring to ring by a "zipper" triangulation (it
keeps the point symmetry of rings with even counts exactly); any closed polygon outline is
meshed by a Delaunay triangulation of its boundary samples and an interior grid, keeping
the triangles whose centroid lies inside. Springs sit on the triangle edges, optionally
also on the diagonals of neighbouring triangle pairs (shear/bending springs).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import Delaunay

from pliant_core.errors import ConfigError

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

REGION_KINDS = ("circle", "polygon", "half_plane")


@dataclass(frozen=True)
class Region:
    """A part of the object with its own stiffness and damping (scales of the base values).

    ``circle``: ``centre`` (m) and ``radius`` (m); ``polygon``: ``vertices`` (m);
    ``half_plane``: points x with ``normal · x >= offset`` (offset in m).
    A spring belongs to the region that contains its midpoint (the last one listed wins).
    """

    kind: str
    stiffness_scale: float = 1.0
    damping_scale: float = 1.0
    centre: tuple[float, float] = (0.0, 0.0)
    radius: float = 0.0
    vertices: tuple[tuple[float, float], ...] = ()
    normal: tuple[float, float] = (1.0, 0.0)
    offset: float = 0.0

    def __post_init__(self) -> None:
        if self.kind not in REGION_KINDS:
            raise ConfigError(f"region.kind {self.kind!r} not in {REGION_KINDS}")
        for name in ("stiffness_scale", "damping_scale"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ConfigError(f"region.{name} must be a finite number > 0, got {v!r}")
        if self.kind == "circle" and not (math.isfinite(self.radius) and self.radius > 0):
            raise ConfigError(f"region.radius must be > 0 m for a circle, got {self.radius!r}")
        if self.kind == "polygon" and len(self.vertices) < 3:
            raise ConfigError("region.vertices needs at least 3 points for a polygon")
        if self.kind == "half_plane" and math.hypot(*self.normal) == 0:
            raise ConfigError("region.normal must be non-zero for a half_plane")

    def contains(self, pts: FloatArray) -> NDArray[np.bool_]:
        """Which of the points ``pts`` (n, 2) lie in this region."""
        if self.kind == "circle":
            c = np.asarray(self.centre)
            return np.asarray(np.hypot(*(pts - c).T) <= self.radius)
        if self.kind == "polygon":
            return points_in_polygon(pts, np.asarray(self.vertices, dtype=float))
        n = np.asarray(self.normal, dtype=float)
        return np.asarray(pts @ (n / np.linalg.norm(n)) >= self.offset)


@dataclass(frozen=True)
class Mesh:
    """Points (m), boundary count, triangles and springs of a planar object.

    Points ``0 .. n_boundary-1`` are the boundary, counter-clockwise; the rest are internal.
    ``spring_k_scale`` / ``spring_c_scale`` are per-spring multipliers from the regions.
    """

    points: FloatArray
    n_boundary: int
    triangles: IntArray
    springs: IntArray
    spring_k_scale: FloatArray = field(repr=False)
    spring_c_scale: FloatArray = field(repr=False)

    @property
    def n_points(self) -> int:
        """Number of mass points (boundary first)."""
        return int(self.points.shape[0])

    @property
    def n_springs(self) -> int:
        """Number of springs."""
        return int(self.springs.shape[0])

    @property
    def boundary(self) -> FloatArray:
        """The boundary points at rest, counter-clockwise, (n_boundary, 2) m."""
        return self.points[: self.n_boundary]

    def rest_lengths(self) -> FloatArray:
        """Each spring's rest length, m."""
        d = self.points[self.springs[:, 1]] - self.points[self.springs[:, 0]]
        return np.asarray(np.hypot(d[:, 0], d[:, 1]))

    def area(self) -> float:
        """Area inside the boundary at rest, m²."""
        return polygon_area(self.boundary)

    def inward_normals(self) -> FloatArray:
        """Unit inward normal at each boundary point (mean of the adjacent edge normals)."""
        return inward_normals(self.boundary)

    def locate(self, point: tuple[float, float]) -> tuple[int, FloatArray]:
        """(triangle index, barycentric weights) of a point inside the rest mesh."""
        p = np.asarray(point, dtype=float)
        tri = self.points[self.triangles]  # (m, 3, 2)
        a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
        v0, v1, v2 = b - a, c - a, p - a
        den = v0[:, 0] * v1[:, 1] - v1[:, 0] * v0[:, 1]
        w1 = (v2[:, 0] * v1[:, 1] - v1[:, 0] * v2[:, 1]) / den
        w2 = (v0[:, 0] * v2[:, 1] - v2[:, 0] * v0[:, 1]) / den
        w0 = 1.0 - w1 - w2
        inside = np.flatnonzero((w0 >= -1e-12) & (w1 >= -1e-12) & (w2 >= -1e-12))
        if inside.size == 0:
            raise ConfigError(f"target point {tuple(p)} m lies outside the object")
        t = int(inside[0])
        return t, np.array([w0[t], w1[t], w2[t]])


def polygon_area(v: FloatArray) -> float:
    """Signed area of the closed polygon ``v`` (positive counter-clockwise), m²."""
    x, y = v[:, 0], v[:, 1]
    return float(0.5 * (np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))


def points_in_polygon(pts: FloatArray, poly: FloatArray) -> NDArray[np.bool_]:
    """Even–odd rule, vectorised over the points."""
    x, y = pts[:, 0][:, None], pts[:, 1][:, None]
    x0, y0 = poly[:, 0][None, :], poly[:, 1][None, :]
    x1, y1 = np.roll(poly[:, 0], -1)[None, :], np.roll(poly[:, 1], -1)[None, :]
    crosses = ((y0 > y) != (y1 > y)) & (x < (x1 - x0) * (y - y0) / np.where(y1 == y0, 1e-300, y1 - y0) + x0)
    return np.asarray(np.count_nonzero(crosses, axis=1) % 2 == 1)


def _segments_intersect(p1: FloatArray, p2: FloatArray, q1: FloatArray, q2: FloatArray) -> bool:
    def orient(a: FloatArray, b: FloatArray, c: FloatArray) -> float:
        return float((b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]))

    d1, d2 = orient(q1, q2, p1), orient(q1, q2, p2)
    d3, d4 = orient(p1, p2, q1), orient(p1, p2, q2)
    return (d1 * d2 < 0) and (d3 * d4 < 0)


def check_simple_polygon(v: FloatArray, what: str = "outline") -> None:
    """Refuse a degenerate or self-intersecting closed polygon."""
    if v.ndim != 2 or v.shape[1] != 2 or v.shape[0] < 3:
        raise ConfigError(f"{what} must be at least 3 points [x, y], got shape {v.shape}")
    if not np.all(np.isfinite(v)):
        raise ConfigError(f"{what} has non-finite coordinates")
    n = len(v)
    edges = np.linalg.norm(np.roll(v, -1, axis=0) - v, axis=1)
    if np.any(edges < 1e-12):
        raise ConfigError(f"{what} has repeated consecutive vertices")
    for i in range(n):
        for j in range(i + 2, n):
            if i == 0 and j == n - 1:
                continue
            if _segments_intersect(v[i], v[(i + 1) % n], v[j], v[(j + 1) % n]):
                raise ConfigError(f"{what} intersects itself (edges {i} and {j})")
    if abs(polygon_area(v)) < 1e-12:
        raise ConfigError(f"{what} has zero area (degenerate)")


def _zipper(inner: list[int], inner_ang: FloatArray, outer: list[int], outer_ang: FloatArray) -> list[list[int]]:
    """Triangles between two closed rings, marching by angle."""
    tris: list[list[int]] = []
    na, nb = len(inner), len(outer)
    if na == 1:
        return [[inner[0], outer[k], outer[(k + 1) % nb]] for k in range(nb)]
    i = j = 0
    while i < na or j < nb:
        a0, b0 = inner[i % na], outer[j % nb]
        next_a = inner_ang[(i + 1) % na] + (2 * math.pi if i + 1 >= na else 0.0)
        next_b = outer_ang[(j + 1) % nb] + (2 * math.pi if j + 1 >= nb else 0.0)
        if j >= nb or (i < na and next_a < next_b - 1e-12):
            tris.append([a0, inner[(i + 1) % na], b0])
            i += 1
        else:
            tris.append([a0, outer[(j + 1) % nb], b0])
            j += 1
    return tris


def disc_mesh(radius: float = 0.05, n_boundary: int = 36, rings: int | None = None, *,
              diagonals: bool = False, regions: tuple[Region, ...] = ()) -> Mesh:
    """A disc of ``radius`` m: ``n_boundary`` boundary points and ``rings`` rings in all.

    Ring r (1 = innermost … rings = boundary) has about ``n_boundary · r / rings`` points
    (an even count, so the mesh is symmetric under a half turn); a single centre point.
    """
    if not (math.isfinite(radius) and radius > 0):
        raise ConfigError(f"radius must be a finite number > 0 m, got {radius!r}")
    if n_boundary < 6 or n_boundary % 2:
        raise ConfigError(f"n_boundary must be an even integer >= 6, got {n_boundary!r}")
    if rings is None:
        rings = max(1, round(n_boundary / (2 * math.pi)))
    if rings < 1:
        raise ConfigError(f"rings must be >= 1, got {rings!r}")
    counts = [n_boundary]
    for r in range(rings - 1, 0, -1):
        c = max(6, 2 * round(n_boundary * r / rings / 2))
        counts.append(c)
    counts.append(1)  # centre
    pts: list[tuple[float, float]] = []
    ring_idx: list[list[int]] = []
    ring_ang: list[FloatArray] = []
    for level, count in enumerate(counts):
        r_here = radius * (rings - level) / rings
        if count == 1:
            ang = np.zeros(1)
        else:
            ang = 2 * np.pi * np.arange(count) / count
        idx = list(range(len(pts), len(pts) + count))
        pts.extend((r_here * math.cos(a), r_here * math.sin(a)) for a in ang)
        ring_idx.append(idx)
        ring_ang.append(ang)
    tris: list[list[int]] = []
    for level in range(len(counts) - 1):
        outer, inner = ring_idx[level], ring_idx[level + 1]
        tris += _zipper(inner, ring_ang[level + 1], outer, ring_ang[level])
    points = np.asarray(pts, dtype=float)
    return _finish(points, n_boundary, np.asarray(tris, dtype=np.int64), diagonals, regions)


def polygon_mesh(vertices: FloatArray | list[list[float]], n_boundary: int = 36, *, spacing: float | None = None,
                 diagonals: bool = False, regions: tuple[Region, ...] = ()) -> Mesh:
    """Any closed simple polygon outline (m), resampled to ``n_boundary`` points by arc length."""
    v = np.asarray(vertices, dtype=float)
    check_simple_polygon(v, "outline")
    if polygon_area(v) < 0:
        v = v[::-1]
    if n_boundary < 3:
        raise ConfigError(f"n_boundary must be >= 3, got {n_boundary!r}")
    closed = np.vstack([v, v[:1]])
    seg = np.linalg.norm(np.diff(closed, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    targets = np.linspace(0.0, s[-1], n_boundary, endpoint=False)
    bx = np.interp(targets, s, closed[:, 0])
    by = np.interp(targets, s, closed[:, 1])
    boundary = np.stack([bx, by], axis=1)
    h = spacing if spacing is not None else s[-1] / n_boundary
    lo, hi = v.min(axis=0), v.max(axis=0)
    gx, gy = np.meshgrid(np.arange(lo[0] + h / 2, hi[0], h), np.arange(lo[1] + h / 2, hi[1], h))
    grid = np.stack([gx.ravel(), gy.ravel()], axis=1)
    grid = grid[points_in_polygon(grid, v)]
    if len(grid):
        # Keep interior points at least half a spacing away from the outline.
        d = np.min(np.linalg.norm(grid[:, None, :] - boundary[None, :, :], axis=2), axis=1)
        grid = grid[d > 0.5 * h]
    points = np.vstack([boundary, grid])
    tri = Delaunay(points).simplices.astype(np.int64)
    cent = points[tri].mean(axis=1)
    tri = tri[points_in_polygon(cent, boundary)]
    return _finish(points, n_boundary, tri, diagonals, regions)


def _finish(points: FloatArray, n_boundary: int, tris: IntArray, diagonals: bool,
            regions: tuple[Region, ...]) -> Mesh:
    # Orient every triangle counter-clockwise (positive area).
    a, b, c = points[tris[:, 0]], points[tris[:, 1]], points[tris[:, 2]]
    area2 = (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0])
    keep = np.abs(area2) > 1e-12 * np.max(np.abs(area2))
    tris, area2 = tris[keep].copy(), area2[keep]
    flip = area2 < 0
    tris[flip] = tris[flip][:, [0, 2, 1]]
    edges = np.sort(np.concatenate([tris[:, [0, 1]], tris[:, [1, 2]], tris[:, [2, 0]]]), axis=1)
    springs = np.unique(edges, axis=0)
    if diagonals:
        # For each interior edge shared by two triangles, join the two opposite vertices.
        opp: dict[tuple[int, int], list[int]] = {}
        for t in tris:
            for k in range(3):
                e = tuple(sorted((int(t[k]), int(t[(k + 1) % 3]))))
                opp.setdefault(e, []).append(int(t[(k + 2) % 3]))  # type: ignore[arg-type]
        diag = [sorted(o) for o in opp.values() if len(o) == 2]
        if diag:
            springs = np.unique(np.vstack([springs, np.asarray(diag, dtype=np.int64)]), axis=0)
    mid = 0.5 * (points[springs[:, 0]] + points[springs[:, 1]])
    k_scale = np.ones(len(springs))
    c_scale = np.ones(len(springs))
    for region in regions:
        inside = region.contains(mid)
        k_scale[inside] = region.stiffness_scale
        c_scale[inside] = region.damping_scale
    return Mesh(points=points, n_boundary=n_boundary, triangles=tris.astype(np.int64),
                springs=springs.astype(np.int64), spring_k_scale=k_scale, spring_c_scale=c_scale)


def inward_normals(boundary: FloatArray) -> FloatArray:
    """Unit inward normals of a counter-clockwise closed polygon's vertices.

    Each is the mean of its two edges' normals; also for a measured (deformed) boundary.
    """
    b = np.asarray(boundary, dtype=float)
    prev_edge = b - np.roll(b, 1, axis=0)
    next_edge = np.roll(b, -1, axis=0) - b
    t = prev_edge / np.linalg.norm(prev_edge, axis=1, keepdims=True) + next_edge / np.linalg.norm(
        next_edge, axis=1, keepdims=True
    )
    n = np.stack([-t[:, 1], t[:, 0]], axis=1)  # left of a CCW tangent = inward
    return np.asarray(n / np.linalg.norm(n, axis=1, keepdims=True))
