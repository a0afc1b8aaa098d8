"""Bevel-tip needle kinematics (Webster et al. unicycle model).

The tip frame g ∈ SE(3) moves as ġ = g (V̂₁ u₁ + V̂₂ u₂) with body twists (linear part first)
V₁ = [0, 0, 1, κ, 0, 0] (insertion at speed u₁ m/s bends the needle with curvature κ 1/m,
toward the tip's −y axis) and V₂ = [0, 0, 0, 0, 0, 1] (rotation about the needle axis at
u₂ rad/s). The same motion in six coordinates q = (x, y, z, α, β, γ), R = R_x(α) R_y(β) R_z(γ),
is :func:`qdot` (singular at β = ±π/2, where α and γ turn about the same axis; the EKF
therefore works on the pose itself). With constant inputs over a step, :func:`step_pose` is
exact (the SE(3) exponential).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


def hat(xi: FloatArray) -> FloatArray:
    """4 × 4 matrix of a twist [v, ω] (linear part first)."""
    v, w = xi[:3], xi[3:]
    m = np.zeros((4, 4))
    m[:3, :3] = [[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]]
    m[:3, 3] = v
    return m


def exp_twist(xi: FloatArray) -> FloatArray:
    """The SE(3) exponential of a twist (closed form: Rodrigues and its left Jacobian)."""
    v, w = np.asarray(xi[:3], float), np.asarray(xi[3:], float)
    th = float(np.linalg.norm(w))
    W = hat(np.concatenate([np.zeros(3), w]))[:3, :3]
    if th < 1e-12:
        R, V = np.eye(3) + W, np.eye(3) + 0.5 * W
    else:
        a, b = math.sin(th) / th, (1 - math.cos(th)) / th**2
        c = (th - math.sin(th)) / th**3
        R = np.eye(3) + a * W + b * W @ W
        V = np.eye(3) + b * W + c * W @ W
    g = np.eye(4)
    g[:3, :3], g[:3, 3] = R, V @ v
    return g


def skew(w: FloatArray) -> FloatArray:
    """[w]×, the 3 × 3 matrix with [w]× v = w × v."""
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


def so3_exp(w: FloatArray) -> FloatArray:
    """The rotation by angle |w| about w (Rodrigues)."""
    th = float(np.linalg.norm(w))
    W = skew(np.asarray(w, dtype=float))
    if th < 1e-12:
        return np.asarray(np.eye(3) + W)
    return np.asarray(np.eye(3) + math.sin(th) / th * W + (1 - math.cos(th)) / th**2 * W @ W)


def so3_log(R: FloatArray) -> FloatArray:
    """The rotation vector w of R (|w| ≤ π): so3_exp(so3_log(R)) = R."""
    c = max(-1.0, min(1.0, (float(np.trace(R)) - 1.0) / 2.0))
    th = math.acos(c)
    v = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    if th < 1e-6:
        return np.asarray(0.5 * v)
    if math.pi - th < 1e-4:  # near π the antisymmetric part vanishes: the axis from R + I
        B = (np.asarray(R) + np.eye(3)) / 2.0
        k = int(np.argmax(np.diag(B)))
        axis = B[:, k] / math.sqrt(max(B[k, k], 1e-300))
        if float(axis @ v) < 0:
            axis = -axis
        return np.asarray(th * axis / np.linalg.norm(axis))
    return np.asarray(th / (2.0 * math.sin(th)) * v)


def twist(u1: float, u2: float, kappa: float) -> FloatArray:
    """The tip's body twist (v, ω) at insertion speed ``u1``, rotation speed ``u2``, curvature ``kappa``."""
    return np.array([0.0, 0.0, u1, kappa * u1, 0.0, u2])


def step_pose(g: FloatArray, u1: float, u2: float, kappa: float, dt: float) -> FloatArray:
    """Tip pose after ``dt`` s at constant speeds (exact)."""
    return np.asarray(g @ exp_twist(twist(u1, u2, kappa) * dt))


def rotation(alpha: float, beta: float, gamma: float) -> FloatArray:
    """R = Rx(α) Ry(β) Rz(γ)."""
    ca, sa, cb, sb, cg, sg = (math.cos(alpha), math.sin(alpha), math.cos(beta), math.sin(beta),
                              math.cos(gamma), math.sin(gamma))
    rx = np.array([[1, 0, 0], [0, ca, -sa], [0, sa, ca]])
    ry = np.array([[cb, 0, sb], [0, 1, 0], [-sb, 0, cb]])
    rz = np.array([[cg, -sg, 0], [sg, cg, 0], [0, 0, 1]])
    return np.asarray(rx @ ry @ rz)


def pose_from_q(q: FloatArray) -> FloatArray:
    """The 4 × 4 pose of (x, y, z, α, β, γ)."""
    g = np.eye(4)
    g[:3, :3] = rotation(q[3], q[4], q[5])
    g[:3, 3] = q[:3]
    return g


def q_from_pose(g: FloatArray) -> FloatArray:
    """(x, y, z, α, β, γ) of a pose; β in [−π/2, π/2] (singular at ±π/2)."""
    R = g[:3, :3]
    beta = math.asin(max(-1.0, min(1.0, float(R[0, 2]))))
    alpha = math.atan2(-float(R[1, 2]), float(R[2, 2]))
    gamma = math.atan2(-float(R[0, 1]), float(R[0, 0]))
    return np.array([g[0, 3], g[1, 3], g[2, 3], alpha, beta, gamma])


def qdot(q: FloatArray, u1: float, u2: float, kappa: float) -> FloatArray:
    """d(x, y, z, α, β, γ)/dt of the unicycle needle model at speeds ``u1``, ``u2``."""
    _, _, _, a, b, c = q
    ca, sa, cb, sb, cg, sg = math.cos(a), math.sin(a), math.cos(b), math.sin(b), math.cos(c), math.sin(c)
    return np.array([u1 * sb, -u1 * sa * cb, u1 * ca * cb,
                     kappa * u1 * cg / cb, kappa * u1 * sg, u2 - kappa * u1 * cg * sb / cb])


def jacobian(q: FloatArray, u1: float, u2: float, kappa: float) -> FloatArray:
    """F = ∂q̇/∂q (6 × 6)."""
    _, _, _, a, b, c = q
    ca, sa, cb, sb, cg, sg = math.cos(a), math.sin(a), math.cos(b), math.sin(b), math.cos(c), math.sin(c)
    F = np.zeros((6, 6))
    F[0, 4] = u1 * cb
    F[1, 3], F[1, 4] = -u1 * ca * cb, u1 * sa * sb
    F[2, 3], F[2, 4] = -u1 * sa * cb, -u1 * ca * sb
    F[3, 4], F[3, 5] = kappa * u1 * sb * cg / cb**2, -kappa * u1 * sg / cb
    F[4, 5] = kappa * u1 * cg
    F[5, 4], F[5, 5] = -kappa * u1 * cg / cb**2, kappa * u1 * sg * sb / cb
    return F


def lie_algebra_rank(kappa: float) -> int:
    """Rank of the span of V₁, V₂ and their Lie brackets up to depth 4 (6 = controllable)."""
    fields = [hat(twist(1.0, 0.0, kappa)), hat(twist(0.0, 1.0, kappa))]
    frontier = list(fields)
    for _ in range(4):
        new = [a @ b - b @ a for a in frontier for b in fields]
        fields += new
        frontier = new
    vecs = np.array([[m[0, 3], m[1, 3], m[2, 3], m[2, 1], m[0, 2], m[1, 0]] for m in fields])
    return int(np.linalg.matrix_rank(vecs, tol=1e-9))
