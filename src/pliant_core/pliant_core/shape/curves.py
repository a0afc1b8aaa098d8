"""Closed desired curves, parametrised by arc length.

Every curve — ellipse, rectangle, square, polygon, or any parametric ``x(t), y(t)`` given as
expressions — becomes a dense counter-clockwise polyline; all geometry (points and tangents
at arc length s, closest point, area) works on it. A curve is refused when it is
degenerate (no area), self-intersecting, or not finite.
"""

from __future__ import annotations

import ast
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from pliant_core.errors import ConfigError

FloatArray = NDArray[np.float64]
KINDS = ("ellipse", "rectangle", "square", "polygon", "parametric", "circle")
_ALLOWED_FUNCS = {"sin": np.sin, "cos": np.cos, "tan": np.tan, "sqrt": np.sqrt, "abs": np.abs, "exp": np.exp,
                  "sign": np.sign, "arctan2": np.arctan2, "minimum": np.minimum, "maximum": np.maximum}
_ALLOWED_NAMES = {"t", "pi"}
_PLACE = {"centre", "rotation"}
_KEYS = {"ellipse": {"a", "b"} | _PLACE, "circle": {"radius"} | _PLACE, "rectangle": {"width", "height"} | _PLACE,
         "square": {"side"} | _PLACE, "polygon": {"vertices"} | _PLACE, "parametric": {"x", "y"} | _PLACE}


def _cross(a: FloatArray, b: FloatArray) -> FloatArray:
    return np.asarray(a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0])


def self_intersections(v: FloatArray) -> list[tuple[int, int]]:
    """Pairs of non-adjacent edges of the closed polyline ``v`` that cross (vectorised)."""
    n = len(v)
    p, r = v, np.roll(v, -1, axis=0) - v
    qp = p[None, :, :] - p[:, None, :]                      # q_j − p_i
    rxs = _cross(r[:, None, :], r[None, :, :])
    with np.errstate(divide="ignore", invalid="ignore"):
        t = _cross(qp, r[None, :, :]) / rxs
        u = _cross(qp, r[:, None, :]) / rxs
    hit = (np.abs(rxs) > 1e-18) & (t > 1e-12) & (t < 1 - 1e-12) & (u > 1e-12) & (u < 1 - 1e-12)
    i, j = np.nonzero(np.triu(hit, 2))
    keep = ~((i == 0) & (j == n - 1))
    return [(int(a), int(b)) for a, b in zip(i[keep], j[keep], strict=True)]


@dataclass(frozen=True)
class Curve:
    """A closed curve as a dense CCW polyline with arc-length bookkeeping."""

    vertices: FloatArray
    description: str = ""
    _seg: FloatArray = field(init=False, repr=False, compare=False)
    _s: FloatArray = field(init=False, repr=False, compare=False)
    _d: FloatArray = field(init=False, repr=False, compare=False)
    _tree: cKDTree = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        v = self.vertices
        if v.ndim != 2 or v.shape[1] != 2 or len(v) < 3:
            raise ConfigError(f"desired shape {self.description}: needs at least 3 points, got {v.shape}")
        if not np.all(np.isfinite(v)):
            raise ConfigError(f"desired shape {self.description}: non-finite coordinates")
        crossings = self_intersections(v)
        if crossings:
            raise ConfigError(f"desired shape {self.description} intersects itself "
                              f"({len(crossings)} crossing(s), first between edges {crossings[0]})")
        area = 0.5 * float(np.sum(_cross(v, np.roll(v, -1, axis=0))))
        perimeter = float(np.sum(np.linalg.norm(np.roll(v, -1, axis=0) - v, axis=1)))
        if perimeter <= 0 or abs(area) < 1e-6 * perimeter**2:
            raise ConfigError(f"desired shape {self.description} is degenerate (area {abs(area):.3g} m², "
                              f"perimeter {perimeter:.3g} m)")
        if area < 0:
            object.__setattr__(self, "vertices", v[::-1].copy())
        seg = np.linalg.norm(np.roll(self.vertices, -1, axis=0) - self.vertices, axis=1)
        keep = seg > 1e-12 * perimeter
        if not np.all(keep):
            object.__setattr__(self, "vertices", self.vertices[keep].copy())
            seg = seg[keep]
        object.__setattr__(self, "_seg", seg)
        object.__setattr__(self, "_s", np.concatenate([[0.0], np.cumsum(seg)]))
        object.__setattr__(self, "_d", np.roll(self.vertices, -1, axis=0) - self.vertices)
        object.__setattr__(self, "_tree", cKDTree(self.vertices))

    @property
    def length(self) -> float:
        """Perimeter, m."""
        return float(self._s[-1])

    @property
    def area(self) -> float:
        """Signed area (positive counter-clockwise), m²."""
        v = self.vertices
        return 0.5 * float(np.sum(_cross(v, np.roll(v, -1, axis=0))))

    @property
    def centroid(self) -> FloatArray:
        """Centroid of the enclosed area, m."""
        v, w = self.vertices, np.roll(self.vertices, -1, axis=0)
        c = _cross(v, w)
        return np.asarray(((v + w) * c[:, None]).sum(axis=0) / (3.0 * c.sum()))

    def _locate(self, s: FloatArray) -> tuple[NDArray[np.int64], FloatArray]:
        s = np.mod(np.asarray(s, dtype=float), self.length)
        k = np.clip(np.searchsorted(self._s, s, side="right") - 1, 0, len(self.vertices) - 1).astype(np.int64)
        frac = (s - self._s[k]) / self._seg[k]
        return k, frac

    def point_at(self, s: FloatArray | float) -> FloatArray:
        """Points at arc length ``s`` (m, any real: it wraps around)."""
        k, frac = self._locate(np.atleast_1d(s))
        v = self.vertices
        nxt = v[(k + 1) % len(v)]
        return np.asarray(v[k] + (nxt - v[k]) * frac[:, None])

    def tangent_at(self, s: FloatArray | float) -> FloatArray:
        """Unit tangents (CCW) at arc length ``s``."""
        k, _ = self._locate(np.atleast_1d(s))
        v = self.vertices
        d = v[(k + 1) % len(v)] - v[k]
        return np.asarray(d / np.linalg.norm(d, axis=1, keepdims=True))

    def closest(self, points: FloatArray) -> tuple[FloatArray, FloatArray]:
        """(arc length, distance) of the closest curve point to each of ``points``.

        Candidates: the segments next to the few nearest vertices (k-d tree), which contain
        the closest point of a dense polyline; then exact projection onto those segments.
        """
        p = np.atleast_2d(points)
        a = self.vertices
        n = len(a)
        _, near = self._tree.query(p, k=min(4, n))
        near = np.atleast_2d(near)
        cand = np.concatenate([near, (near - 1) % n], axis=1)  # segments starting at or ending at them
        d = self._d[cand]
        rel = p[:, None, :] - a[cand]
        t = np.clip(np.einsum("pkj,pkj->pk", rel, d) / np.einsum("pkj,pkj->pk", d, d), 0.0, 1.0)
        gap = rel - t[..., None] * d
        dist = np.sqrt(np.einsum("pkj,pkj->pk", gap, gap))
        best = np.argmin(dist, axis=1)
        rows = np.arange(len(p))
        k = cand[rows, best]
        s = self._s[k] + t[rows, best] * self._seg[k]
        return np.asarray(s), np.asarray(dist[rows, best])

    def radial(self, centre: FloatArray, angles: FloatArray) -> FloatArray:
        """Distance from ``centre`` to the curve along each ray ``angles`` (rad)."""
        return radial_distances(self.vertices, centre, angles)

    def sample(self, n: int) -> FloatArray:
        """``n`` points evenly spaced by arc length from the start, (n, 2) m."""
        return self.point_at(np.linspace(0.0, self.length, n, endpoint=False))


def radial_distances(poly: FloatArray, centre: FloatArray, angles: FloatArray) -> FloatArray:
    """Farthest crossing of each ray from ``centre`` with the closed polygon (vectorised)."""
    dirs = np.stack([np.cos(angles), np.sin(angles)], axis=1)
    a = poly - centre
    e = np.roll(a, -1, axis=0) - a
    den = _cross(dirs[:, None, :], e[None, :, :])
    with np.errstate(divide="ignore", invalid="ignore"):
        r = _cross(a[None, :, :], e[None, :, :]) / den
        u = _cross(a[None, :, :], dirs[:, None, :]) / den
    # u is where the ray meets the edge (0 and 1: its ends). A ray through a vertex meets both
    # edges there, at u = 1 and u = 0 up to rounding (u = -8e-15 refused the rest circle of a
    # 36-point disc): a little slack keeps the crossing.
    slack = 1e-9
    ok = (np.abs(den) > 1e-18) & (u >= -slack) & (u <= 1 + slack) & (r > 0)
    out = np.where(ok, r, -np.inf).max(axis=1)
    if not np.all(np.isfinite(out)):
        raise ConfigError("a feature ray does not meet the shape: its centre lies outside it")
    return np.asarray(out)


def _vec(value: Any, name: str, n: int = 2) -> FloatArray:
    arr = np.asarray(value, dtype=float).reshape(-1)
    if arr.size != n or not np.all(np.isfinite(arr)):
        raise ConfigError(f"desired shape: {name} must be {n} finite numbers, got {value!r}")
    return arr


def _positive(spec: Mapping[str, Any], key: str) -> float:
    if key not in spec:
        raise ConfigError(f"desired shape {spec.get('kind')!r}: missing {key!r} (m)")
    v = spec[key]
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
        raise ConfigError(f"desired shape: {key} must be a finite number > 0 m, got {v!r}")
    return float(v)


def _place(v: FloatArray, spec: Mapping[str, Any]) -> FloatArray:
    rot = float(spec.get("rotation", 0.0))
    c, s = math.cos(rot), math.sin(rot)
    centre = _vec(spec.get("centre", [0.0, 0.0]), "centre")
    return np.asarray(v @ np.array([[c, s], [-s, c]]) + centre)


def _safe_expr(text: str, what: str) -> ast.Expression:
    try:
        tree = ast.parse(text, mode="eval")
    except SyntaxError as exc:
        raise ConfigError(f"desired shape parametric {what}: not an expression: {exc.msg}") from None
    allowed = (ast.Expression, ast.BinOp, ast.UnaryOp, ast.Call, ast.Name, ast.Load, ast.Constant,
               ast.Add, ast.Sub, ast.Mult, ast.Div, ast.Pow, ast.USub, ast.UAdd, ast.Mod)
    for node in ast.walk(tree):
        if not isinstance(node, allowed):
            raise ConfigError(f"desired shape parametric {what}: {type(node).__name__} is not allowed")
        if isinstance(node, ast.Name) and node.id not in _ALLOWED_NAMES | set(_ALLOWED_FUNCS):
            raise ConfigError(f"desired shape parametric {what}: unknown name {node.id!r}; "
                              f"allowed: t, pi, {', '.join(sorted(_ALLOWED_FUNCS))}")
        if isinstance(node, ast.Call) and not (isinstance(node.func, ast.Name) and node.func.id in _ALLOWED_FUNCS):
            raise ConfigError(f"desired shape parametric {what}: only the functions "
                              f"{', '.join(sorted(_ALLOWED_FUNCS))} may be called")
    return tree


def curve_from_config(spec: Mapping[str, Any], samples: int = 720) -> Curve:
    """A desired curve from its configuration (a mapping with ``kind``; lengths in m, angles in rad).

    - ``ellipse``: ``a``, ``b`` (semi-axes); ``circle``: ``radius``;
    - ``rectangle``: ``width``, ``height``; ``square``: ``side``;
    - ``polygon``: ``vertices`` [[x, y], …];
    - ``parametric``: ``x``, ``y`` expressions of ``t`` ∈ [0, 2π) (sin, cos, sqrt, … and pi);
    every kind takes ``centre`` [x, y] and ``rotation`` (a polygon's vertices are rotated about
    the origin, then moved by the centre, like the other kinds' own coordinates).
    """
    if not isinstance(spec, Mapping) or "kind" not in spec:
        raise ConfigError(f"desired shape must be a mapping with 'kind' (one of {KINDS}), got {spec!r}")
    kind = spec["kind"]
    allowed = _KEYS.get(kind)
    if allowed is not None:
        unknown = set(spec) - allowed - {"kind"}
        if unknown:
            raise ConfigError(f"desired shape {kind}: unknown key(s) {sorted(unknown)}; allowed: {sorted(allowed)}")
    t = np.linspace(0.0, 2 * math.pi, samples, endpoint=False)
    if kind in ("ellipse", "circle"):
        a = _positive(spec, "radius") if kind == "circle" else _positive(spec, "a")
        b = a if kind == "circle" else _positive(spec, "b")
        v = _place(np.stack([a * np.cos(t), b * np.sin(t)], axis=1), spec)
        desc = f"{kind} {2 * a * 1e3:.1f} × {2 * b * 1e3:.1f} mm"
    elif kind in ("rectangle", "square"):
        w = _positive(spec, "side") if kind == "square" else _positive(spec, "width")
        h = w if kind == "square" else _positive(spec, "height")
        per_side = max(samples // 4, 2)
        u = np.linspace(-0.5, 0.5, per_side, endpoint=False)
        corners = np.array([[-w / 2, -h / 2], [w / 2, -h / 2], [w / 2, h / 2], [-w / 2, h / 2]])
        edges = [corners[k] + (u[:, None] + 0.5) * (corners[(k + 1) % 4] - corners[k]) for k in range(4)]
        v = _place(np.vstack(edges), spec)
        desc = f"{kind} {w * 1e3:.1f} × {h * 1e3:.1f} mm"
    elif kind == "polygon":
        verts = np.asarray(spec.get("vertices", []), dtype=float)
        if verts.ndim != 2 or verts.shape[1] != 2:
            raise ConfigError("desired shape polygon: vertices must be a list of [x, y] pairs (m)")
        verts = _place(verts, spec)
        v, desc = verts, f"polygon of {len(verts)} vertices"
        if len(verts) >= 3 and not self_intersections(verts):
            closed = np.vstack([verts, verts[:1]])
            seg = np.linalg.norm(np.diff(closed, axis=0), axis=1)
            s = np.concatenate([[0.0], np.cumsum(seg)])
            keep = np.unique(np.concatenate([s[:-1], np.linspace(0, s[-1], samples, endpoint=False)]))
            v = np.stack([np.interp(keep, s, closed[:, 0]), np.interp(keep, s, closed[:, 1])], axis=1)
    elif kind == "parametric":
        env = {"t": t, "pi": math.pi, **_ALLOWED_FUNCS}
        coords = []
        for axis in ("x", "y"):
            if axis not in spec or not isinstance(spec[axis], str):
                raise ConfigError(f"desired shape parametric: {axis!r} must be an expression of t (string)")
            code = compile(_safe_expr(spec[axis], axis), f"<{axis}(t)>", "eval")
            try:
                val = eval(code, {"__builtins__": {}}, env)
            except (ArithmeticError, ValueError, TypeError) as exc:
                raise ConfigError(f"desired shape parametric {axis}: cannot evaluate: {exc}") from None
            coords.append(np.broadcast_to(np.asarray(val, dtype=float), t.shape))
        v = _place(np.stack(coords, axis=1), spec)
        desc = f"parametric ({spec['x']}, {spec['y']})"
    else:
        raise ConfigError(f"desired shape kind {kind!r} not in {KINDS}")
    return Curve(np.asarray(v, dtype=float), desc)
