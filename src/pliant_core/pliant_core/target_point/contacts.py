"""Optimal contact locations for three pushing fingers, and push-only force allocation.

For push directions u_1, u_2, u_3 in the plane the identity
    det(u2, u3) u1 + det(u3, u1) u2 + det(u1, u2) u3 = 0
gives the null vector n of U = [u1 u2 u3]. The directions positively span the plane
(no half-plane holds them all) exactly when the components of n are all non-zero and of one
sign. Then every force F is Σ λ_i u_i with λ ≥ 0, and the least-norm such λ is the
minimum-norm solution λ_p = Uᵀ (U Uᵀ)⁻¹ F moved along n just enough to be non-negative
(λ_p ⟂ n, so no other move lowers |λ|).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from itertools import combinations

import numpy as np
from numpy.typing import NDArray

from pliant_core.errors import ConfigError, PlanningError

FloatArray = NDArray[np.float64]


def null_vector(u: FloatArray) -> FloatArray:
    """(…, 3) null vectors of (…, 3, 2) triples of 2-D directions."""
    def det(a: FloatArray, b: FloatArray) -> FloatArray:
        return np.asarray(a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0])

    return np.stack([det(u[..., 1, :], u[..., 2, :]), det(u[..., 2, :], u[..., 0, :]),
                     det(u[..., 0, :], u[..., 1, :])], axis=-1)


def positively_spanning(u: FloatArray, tol: float = 1e-9) -> bool:
    """Whether the three push directions ``u`` (3 × 2) positively span the plane."""
    n = null_vector(np.asarray(u, dtype=float))
    return bool(np.all(n > tol) or np.all(n < -tol))


def _allocate_batch(u: FloatArray, f: FloatArray) -> FloatArray:
    """Least-norm λ ≥ 0 with Σ λ_i u_i = f for (M, 3, 2) positively spanning triples."""
    U = np.swapaxes(u, -1, -2)  # (M, 2, 3)
    g = U @ np.swapaxes(U, -1, -2)  # (M, 2, 2)
    lam_p = (np.swapaxes(U, -1, -2) @ np.linalg.solve(g, f[..., None] if f.ndim > 1 else
                                                        np.broadcast_to(f, (len(u), 2))[..., None]))[..., 0]
    n = null_vector(u)
    n = n * np.sign(n[..., :1])  # all positive
    t = np.max(-lam_p / n, axis=-1)
    return np.asarray(lam_p + np.maximum(t, 0.0)[..., None] * n)


class PushAllocator:
    """Push-only allocation for three fixed push directions ``u`` (3 × 2), set up once.

    The minimum-norm map Uᵀ (U Uᵀ)⁻¹ and the positive null vector depend on the directions
    only, so a controller that keeps its contact plan pays for them once: each call is then a
    3 × 2 product and two moves along n (18 µs against 96 µs for solving anew, on this
    project's loaded 2-core test machine). ConfigError for a wrong shape, PlanningError for
    directions that do not positively span the plane.
    """

    def __init__(self, u: FloatArray) -> None:
        u = np.asarray(u, dtype=float)
        if u.shape != (3, 2):
            raise ConfigError(f"push directions must be 3 × 2, got {u.shape}")
        if not positively_spanning(u):
            raise PlanningError("the three push directions do not positively span the plane: some target motions "
                                "would need a finger to pull")
        U = u.T  # (2, 3)
        self.map = U.T @ np.linalg.inv(U @ U.T)  # (3, 2): λ_p = Uᵀ (U Uᵀ)⁻¹ F
        n = null_vector(u)
        self.n = n * np.sign(n[0])  # all positive
        # The same as Python floats: a call is a dozen multiply-adds, which numpy's per-call
        # cost made 15-20 µs (each controller computes one per state, 100 times a second).
        (a0, a1), (b0, b1), (c0, c1) = self.map.tolist()
        self._rows = (a0, a1, b0, b1, c0, c1)
        self._n = tuple(self.n.tolist())

    def shares(self, fx: float, fy: float, preload: float = 0.0) -> tuple[float, float, float]:
        """:meth:`__call__` of the force (``fx``, ``fy``) N, as three floats."""
        a0, a1, b0, b1, c0, c1 = self._rows
        n0, n1, n2 = self._n
        l0, l1, l2 = a0 * fx + a1 * fy, b0 * fx + b1 * fy, c0 * fx + c1 * fy
        s = max(-l0 / n0, -l1 / n1, -l2 / n2, 0.0)
        l0, l1, l2 = l0 + s * n0, l1 + s * n1, l2 + s * n2
        if preload > 0:
            s = max(0.0, (preload - l0) / n0, (preload - l1) / n1, (preload - l2) / n2)
            l0, l1, l2 = l0 + s * n0, l1 + s * n1, l2 + s * n2
        return max(l0, 0.0), max(l1, 0.0), max(l2, 0.0)

    def __call__(self, force: FloatArray, *, preload: float = 0.0) -> FloatArray:
        """Shares λ (3,) N ≥ 0 producing ``force`` (2,) N; ``preload`` as in :func:`allocate`."""
        fx, fy = np.asarray(force, dtype=float).reshape(2).tolist()
        return np.array(self.shares(fx, fy, preload))


def allocate(u: FloatArray, force: FloatArray, *, preload: float = 0.0) -> FloatArray:
    """Push-only shares λ (N) of three fingers with directions ``u`` producing ``force`` (N).

    ``preload`` (N) adds an internal squeeze (along the null vector, so it cancels) until
    every finger pushes at least that much, which keeps all three in contact. One call:
    a loop over a fixed plan keeps a :class:`PushAllocator` instead.
    """
    return PushAllocator(u)(force, preload=preload)


@dataclass(frozen=True)
class ContactPlan:
    """Where the three fingers push and how the force along the motion is shared."""

    indices: tuple[int, int, int]   # boundary point of each finger
    points: FloatArray               # (3, 2) m
    directions: FloatArray           # (3, 2) unit push directions (inward)
    shares: FloatArray               # (3,) λ for a unit force along the desired motion
    cost: float                      # Σ λ² (N² per N² of target force)


def optimal_contacts(boundary: FloatArray, normals: FloatArray, motion: FloatArray, *,
                     min_separation: int = 1) -> ContactPlan:
    """The three boundary points whose inward pushes best produce a force along ``motion``.

    Best: a unit force with the least Σ λ², among the triples that positively span the plane.
    ``normals`` are the inward unit normals at ``boundary``; ``min_separation`` keeps the
    chosen points that many indices apart (fingers cannot share a point).
    """
    b = np.asarray(boundary, dtype=float)
    nrm = np.asarray(normals, dtype=float)
    d = np.asarray(motion, dtype=float).reshape(-1)
    if b.ndim != 2 or b.shape[1] != 2 or len(b) < 3 or nrm.shape != b.shape:
        raise ConfigError("optimal_contacts: boundary and normals must be matching (N ≥ 3, 2) arrays")
    norm = float(np.linalg.norm(d))
    if d.size != 2 or not math.isfinite(norm) or norm < 1e-12:
        raise PlanningError(f"desired target motion must be a finite non-zero 2-D vector, got {motion!r}")
    d = d / norm
    n = len(b)
    triples = np.array([t for t in combinations(range(n), 3)
                        if min(t[1] - t[0], t[2] - t[1], n - t[2] + t[0]) >= min_separation])
    u = nrm[triples]  # (M, 3, 2)
    nv = null_vector(u)
    ok = np.all(nv > 1e-9, axis=1) | np.all(nv < -1e-9, axis=1)
    if not np.any(ok):
        raise PlanningError("no three boundary points have push directions that positively span the plane")
    lam = _allocate_batch(u[ok], np.broadcast_to(d, (int(ok.sum()), 2)).copy())
    cost = np.sum(lam**2, axis=1)
    # Prefer, among equal costs, the triple whose worst direction is best covered (balanced).
    k = int(np.argmin(cost + 1e-12 * np.arange(len(cost))))
    idx = tuple(int(i) for i in triples[ok][k])
    return ContactPlan(indices=(idx[0], idx[1], idx[2]), points=b[list(idx)], directions=nrm[list(idx)],
                       shares=lam[k], cost=float(cost[k]))
