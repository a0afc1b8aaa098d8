"""Linear statics of the object with its contact points held (the controller's model).

At rest every spring has its rest length, so the tangent stiffness is K = Σ k e eᵀ blocks.
Holding the contact points, the free points settle at Δx_f = G Δx_c, G = −K_ff⁻¹ K_fc, and
the fingers must apply f_c = S Δx_c with the Schur complement S = K_cc + K_cf G.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray
from scipy.sparse.linalg import splu

from pliant_core.deformable.mesh import Mesh
from pliant_core.errors import ConfigError

FloatArray = NDArray[np.float64]


def rest_stiffness(mesh: Mesh, stiffness: float) -> sp.csr_matrix:
    """2n × 2n tangent stiffness at rest (N/m); x and y of point i are rows 2i and 2i+1."""
    p = mesh.points
    i, j = mesh.springs[:, 0], mesh.springs[:, 1]
    d = p[j] - p[i]
    e = d / np.linalg.norm(d, axis=1, keepdims=True)
    k = stiffness * mesh.spring_k_scale
    blk = k[:, None, None] * e[:, :, None] * e[:, None, :]
    rows, cols, vals = [], [], []
    for a, b, sign in ((i, i, 1.0), (j, j, 1.0), (i, j, -1.0), (j, i, -1.0)):
        for r in range(2):
            for c in range(2):
                rows.append(2 * a + r)
                cols.append(2 * b + c)
                vals.append(sign * blk[:, r, c])
    n = 2 * mesh.n_points
    return sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(n, n))


class StaticModel:
    """The object's linear statics with points ``contact_nodes`` held."""

    def __init__(self, mesh: Mesh, stiffness: float, contact_nodes: NDArray[np.int64] | list[int]) -> None:
        if stiffness <= 0:
            raise ConfigError(f"model stiffness must be > 0 N/m, got {stiffness!r}")
        self.mesh = mesh
        self.contact_nodes = np.asarray(contact_nodes, dtype=np.int64)
        K = rest_stiffness(mesh, stiffness).tocsc()
        c_dof = np.stack([2 * self.contact_nodes, 2 * self.contact_nodes + 1], axis=1).reshape(-1)
        free = np.setdiff1d(np.arange(2 * mesh.n_points), c_dof)
        self.c_dof, self.f_dof = c_dof, free
        Kff = K[free][:, free].tocsc()
        Kfc = K[free][:, c_dof].toarray()
        try:
            lu = splu(Kff)
            G = -lu.solve(Kfc)
        except RuntimeError as exc:  # singular: some free points are not held by any contact
            raise ConfigError(f"the contacts do not hold the object in place: {exc}") from None
        self.G = G
        self.S = np.asarray(K[c_dof][:, c_dof].toarray() + K[c_dof][:, free].toarray() @ G)
        self.rest_contacts = mesh.points[self.contact_nodes].copy()

    def points(self, contacts: FloatArray) -> FloatArray:
        """All point positions (m) with the contacts at ``contacts`` (linear model)."""
        dxc = (np.asarray(contacts) - self.rest_contacts).reshape(-1)
        x = self.mesh.points.copy().reshape(-1)
        x[self.c_dof] += dxc
        x[self.f_dof] += self.G @ dxc
        return x.reshape(-1, 2)

    def contact_forces(self, contacts: FloatArray) -> FloatArray:
        """Forces (N) the fingers must apply to hold the contacts at ``contacts``."""
        dxc = (np.asarray(contacts) - self.rest_contacts).reshape(-1)
        return np.asarray(self.S @ dxc).reshape(-1, 2)
