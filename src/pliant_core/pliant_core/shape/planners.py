"""Where the contacts should go.

- :class:`ShortestDistancePlanner` — each contact to its closest desired-curve point,
  order preserved; computed once from the first contact positions.
- :class:`OptimizationPlanner` — contact locations on the desired curve, s_i by arc length,
  minimising Σ ½ k (|C(s_{i+1}) − C(s_i)| − l_i)² + w Σ |C(s_i) − p_i(0)|² subject to the
  ordering s_i + gap ≤ s_{i+1}; solved by sequential QP: linearise C about the current s,
  solve the QP in δs with OSQP (set up once; P, q and bounds updated; warm-started;
  trust region), repeat until ‖δs‖ is small. Status checked: infeasible → PlanningError.
- :class:`EstimationPlanner` — shape features f (radial distances of the boundary about the
  desired centroid), shape Jacobian J = ∂f/∂p_c by finite differences on the linear static
  model, refined online by Broyden's update; each call moves the desired contacts by
  −λ J⁺ (f − f_d), step-limited.

Every planner also gives the reference points p^d used for the shape error e_i = p_ci − p^d_i,
and ``state()`` / ``restore(state)``: what it has learnt of the run (the plan made from the
initial contacts, the refined Jacobian) as named arrays, so that a respawned planner goes on
with the same plan instead of planning again from the deformed object.
"""

from __future__ import annotations

import math
import time
from typing import Protocol

import numpy as np
import osqp
import scipy.sparse as sp
from numpy.typing import NDArray

from pliant_core.deformable.statics import StaticModel
from pliant_core.errors import ConfigError, PlanningError
from pliant_core.shape.correspondence import ordered_params, shortest_distance_targets
from pliant_core.shape.curves import Curve, radial_distances

FloatArray = NDArray[np.float64]
PLANNERS = ("optimization", "estimation", "shortest_distance")  # built in; plug-ins: pliant_core.shape.registry
_SOLVED = (int(osqp.SolverStatus.OSQP_SOLVED), int(osqp.SolverStatus.OSQP_SOLVED_INACCURATE))


class ShapePlanner(Protocol):
    """What the shape_planner node and the experiment mode need of a planner.

    ``plan`` is called at ``plan_rate_hz`` with the measured contacts (n, 2) and the object's
    boundary; it returns the desired contact points (n, 2), or raises PlanningError (the plan
    is then refused and the last one kept). ``reference`` gives the points the shape error is
    measured against. ``state`` / ``restore`` carry what the planner learnt (named arrays) to
    a respawned node. ``solve_times`` collects each plan's compute time, s.
    """

    name: str
    curve: Curve
    solve_times: list[float]

    def plan(self, contacts: FloatArray, boundary: FloatArray | None = None) -> FloatArray:
        """Desired contact positions (n, 2) m from the current contacts (and boundary)."""
        ...

    def reference(self, contacts: FloatArray) -> FloatArray:
        """Where the contacts are judged against (the metrics' desired points), (n, 2) m."""
        ...

    def state(self) -> dict[str, FloatArray]:
        """What the planner has accumulated, as named arrays (a checkpoint)."""
        ...

    def restore(self, state: dict[str, FloatArray]) -> None:
        """Carry on from a :meth:`state` (ConfigError when it does not fit)."""
        ...


def _points(a: FloatArray, name: str) -> FloatArray:
    pts = np.asarray(a, dtype=float)
    if pts.ndim != 2 or pts.shape[1] != 2 or not np.all(np.isfinite(pts)):
        raise ValueError(f"checkpoint {name}: shape {pts.shape}, needs (n, 2) finite points")
    return pts


def check_reachable(targets: FloatArray, start: FloatArray, max_displacement: float) -> None:
    """PlanningError naming the contact when a target is beyond ``max_displacement`` of its start."""
    dist = np.linalg.norm(targets - start, axis=1)
    k = int(np.argmax(dist))
    if dist[k] > max_displacement:
        raise PlanningError(
            f"desired shape is unreachable: contact {k} would move {dist[k] * 1e3:.1f} mm, more than "
            f"max_contact_displacement = {max_displacement * 1e3:.1f} mm"
        )


class ShortestDistancePlanner:
    """Each contact to its nearest point of the desired curve (the baseline)."""

    name = "shortest_distance"

    def __init__(self, curve: Curve, *, max_displacement: float = math.inf) -> None:
        self.curve = curve
        self.max_displacement = max_displacement
        self.targets: FloatArray | None = None
        self.solve_times: list[float] = []

    def plan(self, contacts: FloatArray, boundary: FloatArray | None = None) -> FloatArray:
        """Desired contact positions (n, 2) m; see :class:`ShapePlanner`."""
        if self.targets is None:
            t0 = time.perf_counter()
            self.targets = shortest_distance_targets(self.curve, contacts)
            self.solve_times.append(time.perf_counter() - t0)
            check_reachable(self.targets, contacts, self.max_displacement)
        return self.targets

    def reference(self, contacts: FloatArray) -> FloatArray:
        """The contacts' reference points (n, 2) m; see :class:`ShapePlanner`."""
        return self.plan(contacts)

    def state(self) -> dict[str, FloatArray]:
        """What this planner has accumulated (a checkpoint)."""
        return {} if self.targets is None else {"targets": self.targets}

    def restore(self, state: dict[str, FloatArray]) -> None:
        """Carry on from :meth:`state`."""
        if "targets" in state:
            self.targets = _points(state["targets"], "targets")


class OptimizationPlanner:
    """Desired contacts by a quadratic programme (OSQP) along the desired curve."""

    name = "optimization"

    def __init__(self, curve: Curve, *, stiffness: float = 1.0, distance_weight: float = 0.2,
                 trust_region: float | None = None, max_iterations: int = 50, tolerance: float = 1e-6,
                 max_displacement: float = math.inf, osqp_max_iter: int = 20000) -> None:
        if stiffness <= 0 or distance_weight < 0:
            raise ConfigError("optimization planner: stiffness must be > 0 and distance_weight >= 0")
        self.curve = curve
        self.k, self.w = float(stiffness), float(distance_weight) * float(stiffness)
        self.trust = trust_region if trust_region is not None else 0.05 * curve.length
        self.max_iterations, self.tol = max_iterations, tolerance
        self.max_displacement = max_displacement
        self.osqp_max_iter = osqp_max_iter
        self.targets: FloatArray | None = None
        self.params: FloatArray | None = None
        self.iterations = 0
        self.solve_times: list[float] = []
        self._solver: osqp.OSQP | None = None
        self._n = 0

    def _structure(self, n: int) -> None:
        """The QP's fixed sparsity.

        P's upper triangle is cyclic tridiagonal; A holds the ordering rows (s_{i+1} − s_i,
        the last wrapping to the first) and a trust region.
        """
        entries = sorted({(min(i, j), max(i, j)) for i in range(n) for j in (i, (i + 1) % n)},
                         key=lambda rc: (rc[1], rc[0]))  # CSC order: by column, then row
        rows = np.array([r for r, _ in entries])
        cols = np.array([c for _, c in entries])
        self._P = sp.csc_matrix((np.ones(len(entries)), (rows, cols)), shape=(n, n))
        self._P.sort_indices()
        index = {}
        for col in range(n):
            for k in range(self._P.indptr[col], self._P.indptr[col + 1]):
                index[(int(self._P.indices[k]), col)] = k
        nxt = (np.arange(n) + 1) % n
        self._nxt = nxt
        self._diag = np.array([index[(i, i)] for i in range(n)])
        self._off = np.array([index[(min(i, int(j)), max(i, int(j)))] for i, j in enumerate(nxt)])
        ar = np.concatenate([np.arange(n), np.arange(n), n + np.arange(n)])
        ac = np.concatenate([nxt, np.arange(n), np.arange(n)])
        av = np.concatenate([np.ones(n), -np.ones(n), np.ones(n)])
        self._A = sp.csc_matrix((av, (ar, ac)), shape=(2 * n, n))

    def _qp(self, s: FloatArray, p0: FloatArray, rest: FloatArray) -> tuple[FloatArray, FloatArray]:
        """P's data (in the fixed sparsity) and q of the QP in δs about ``s``."""
        C, T = self.curve.point_at(s), self.curve.tangent_at(s)
        nxt = self._nxt
        chord = C[nxt] - C
        L = np.linalg.norm(chord, axis=1)
        u = chord / np.maximum(L, 1e-12)[:, None]
        # Chord length linearised: r_i(δ) ≈ (L_i − l_i) + a_i δ_{i+1} − b_i δ_i
        a = np.einsum("ij,ij->i", u, T[nxt])
        b = np.einsum("ij,ij->i", u, T)
        r0 = L - rest
        k, w = self.k, self.w
        # Index sets below are permutations (no repeats), so plain fancy-index adds are exact.
        data = np.zeros(self._P.nnz)
        data[self._diag] = k * b**2 + 2 * w + 1e-9 * k
        data[self._diag[nxt]] += k * a**2
        data[self._off] += -k * a * b
        q = -k * b * r0 + 2 * w * np.einsum("ij,ij->i", C - p0, T)
        q[nxt] += k * a * r0
        return data, q

    def objective(self, s: FloatArray, p0: FloatArray, rest: FloatArray) -> float:
        """The energy-like criterion Σ ½ k (|C_{i+1} − C_i| − l_i)² + w Σ |C_i − p_i(0)|²."""
        C = self.curve.point_at(s)
        d = C[self._nxt] - C
        chord = np.sqrt(d[:, 0] ** 2 + d[:, 1] ** 2)
        return float(0.5 * self.k * np.sum((chord - rest) ** 2) + self.w * np.sum((C - p0) ** 2))

    def plan(self, contacts: FloatArray, boundary: FloatArray | None = None) -> FloatArray:
        """Desired contact positions (n, 2) m; see :class:`ShapePlanner`."""
        if self.targets is not None:
            return self.targets
        t0 = time.perf_counter()
        p0 = np.asarray(contacts, dtype=float)
        n = len(p0)
        length = self.curve.length
        gap = 0.05 * length / n
        s = ordered_params(self.curve, p0, gap)
        rest = np.linalg.norm(np.roll(p0, -1, axis=0) - p0, axis=1)
        # Keep the rest spacing's proportions but let the total follow the new perimeter.
        rest *= length / rest.sum()
        if self._n != n:
            self._structure(n)
            self._solver = None
        iters = 0
        f0: float | None = None
        for iters in range(1, self.max_iterations + 1):
            data, q = self._qp(s, p0, rest)
            gaps = np.roll(s, -1) - s
            gaps[-1] += length
            lower = np.concatenate([gap - gaps, -self.trust * np.ones(n)])
            upper = np.concatenate([np.full(n, np.inf), self.trust * np.ones(n)])
            if self._solver is None:
                P = self._P.copy()
                P.data = data
                self._solver = osqp.OSQP()
                self._solver.setup(P, q, self._A, lower, upper, verbose=False, eps_abs=1e-8, eps_rel=1e-6,
                                   max_iter=self.osqp_max_iter, polishing=False, warm_starting=True)
                self._n = n
            else:
                self._solver.update(Px=data, q=q, l=lower, u=upper)
                # Steps shrink as SQP converges: warm-start the primal at zero, keep the duals.
                self._solver.warm_start(x=np.zeros(n))
            res = self._solver.solve(raise_error=False)
            if res.info.status_val not in _SOLVED:
                raise PlanningError(f"optimization planner: OSQP {res.info.status} at iteration {iters}"
                                    + (" (contact ordering cannot be met)" if "infeasible" in res.info.status else ""))
            step = np.asarray(res.x)
            # Backtracking: the curve is a polyline, so at a vertex the linear model can
            # overshoot to the other side and back; accept only steps that lower the criterion.
            if f0 is None:
                f0 = self.objective(s, p0, rest)
            accepted = False
            for _ in range(12):
                f1 = self.objective(s + step, p0, rest)
                if f1 <= f0:
                    accepted = True
                    f0 = f1
                    break
                step = 0.5 * step
            if not accepted:
                break  # stationary (at a kink of the polyline)
            s = s + step
            if np.max(np.abs(step)) < self.tol * length:
                break
        self.iterations = iters
        self.params = s
        self.targets = self.curve.point_at(s)
        self.solve_times.append(time.perf_counter() - t0)
        check_reachable(self.targets, p0, self.max_displacement)
        return self.targets

    def replan(self, contacts: FloatArray) -> FloatArray:
        """Solve again from ``contacts`` (the OSQP workspace is reused and warm-started)."""
        self.targets = None
        return self.plan(contacts)

    def reference(self, contacts: FloatArray) -> FloatArray:
        """The contacts' reference points (n, 2) m; see :class:`ShapePlanner`."""
        return self.plan(contacts)

    def state(self) -> dict[str, FloatArray]:
        """What this planner has accumulated (a checkpoint)."""
        if self.targets is None or self.params is None:
            return {}
        return {"targets": self.targets, "params": self.params}

    def restore(self, state: dict[str, FloatArray]) -> None:
        """Carry on from :meth:`state`."""
        if "targets" in state and "params" in state:
            self.targets = _points(state["targets"], "targets")
            self.params = np.asarray(state["params"], dtype=float)


class EstimationPlanner:
    """Shape-Jacobian planner: moves the contacts by the estimated Jacobian of shape features.

    Features: radial distances of the boundary along rays from the desired centroid, plus
    each contact's polar angle (times the mean radius, so in m) to hold the contacts' angular
    places — without them, motion along the boundary is unobserved and drifts.

    The rays go through the fingers' rest angles (one each; ``n_features`` > 0: that many
    evenly spaced instead). Rays between the fingers measure the boundary's chords there,
    which no placement of the fingers can bring onto a square's corner: with 72 even rays the
    square ended 0.96-1.25 % of R off (model stiffness -30 %, 0, +30 %), with the rays through
    the fingers 1.3-3.5e-5 R (the ellipse 0.25 % and 1e-6 R).

    Its loop runs around the fingers' (10 Hz): the fingers must follow a plan step well within
    a planning interval. With finger gains soft enough for 40 ms of loop delay (kp 15, kd 2,
    ki 90) it diverged on the ellipse with the model 30 % too stiff.
    """

    name = "estimation"

    def __init__(self, curve: Curve, model: StaticModel, *, n_features: int | None = None, gain: float = 0.5,
                 max_step: float = 0.002, broyden: bool = True, fd_step: float = 1e-4,
                 max_displacement: float = math.inf) -> None:
        self.curve = curve
        self.model = model
        self.centre = curve.centroid
        rel = model.rest_contacts - self.centre
        self.scale = float(np.mean(np.linalg.norm(rel, axis=1)))
        self.phi0 = np.arctan2(rel[:, 1], rel[:, 0])
        if n_features:
            self.angles = np.linspace(0.0, 2 * math.pi, n_features, endpoint=False)
        else:
            self.angles = self.phi0.copy()  # one ray through each finger's rest place
        self.m = len(self.angles)
        self.f_d = np.concatenate([curve.radial(self.centre, self.angles), self.scale * self.phi0])
        self.gain, self.max_step, self.broyden = gain, max_step, broyden
        self.max_displacement = max_displacement
        self.J = self._jacobian(model.rest_contacts, fd_step)
        self._last: tuple[FloatArray, FloatArray] | None = None
        self.solve_times: list[float] = []
        self.start: FloatArray | None = None

    def features(self, boundary: FloatArray, contacts: FloatArray) -> FloatArray:
        """The feature vector of a boundary and its contacts (radii, then angles × mean radius), m."""
        rel = contacts - self.centre
        phi = np.arctan2(rel[:, 1], rel[:, 0])
        phi = self.phi0 + np.angle(np.exp(1j * (phi - self.phi0)))  # nearest branch to the start
        return np.concatenate([radial_distances(boundary, self.centre, self.angles), self.scale * phi])

    def _boundary(self, contacts: FloatArray) -> FloatArray:
        return self.model.points(contacts)[: self.model.mesh.n_boundary]

    def _jacobian(self, contacts: FloatArray, h: float) -> FloatArray:
        """∂f/∂p_c by central finite differences on the linear static model (m/m)."""
        flat = contacts.reshape(-1)
        J = np.zeros((len(self.f_d), flat.size))
        for k in range(flat.size):
            plus, minus = flat.copy(), flat.copy()
            plus[k] += h
            minus[k] -= h
            pp, pm = plus.reshape(-1, 2), minus.reshape(-1, 2)
            J[:, k] = (self.features(self._boundary(pp), pp) - self.features(self._boundary(pm), pm)) / (2 * h)
        return J

    def plan(self, contacts: FloatArray, boundary: FloatArray | None = None) -> FloatArray:
        """Desired contacts for the next interval, from the measured boundary."""
        t0 = time.perf_counter()
        pc = np.asarray(contacts, dtype=float)
        if self.start is None:
            self.start = pc.copy()
        b = boundary if boundary is not None else self._boundary(pc)
        f = self.features(b, pc)
        if self.broyden and self._last is not None:
            f_prev, p_prev = self._last
            dr = (pc - p_prev).reshape(-1)
            ds = f - f_prev
            nr = float(dr @ dr)
            if nr > 1e-12:  # only from real motion, not from sensor noise
                self.J += np.outer(ds - self.J @ dr, dr) / nr
        self._last = (f, pc.copy())
        sol: FloatArray = np.linalg.lstsq(self.J, f - self.f_d, rcond=1e-6)[0]
        step = -self.gain * sol.reshape(-1, 2)
        norms = np.linalg.norm(step, axis=1)
        scale = np.minimum(1.0, self.max_step / np.maximum(norms, 1e-15))
        target: FloatArray = pc + step * scale[:, None]
        check_reachable(target, self.start, self.max_displacement)
        self.solve_times.append(time.perf_counter() - t0)
        return target

    def reference(self, contacts: FloatArray) -> FloatArray:
        """The contacts' reference points (n, 2) m; see :class:`ShapePlanner`."""
        return shortest_distance_targets(self.curve, contacts)

    def state(self) -> dict[str, FloatArray]:
        """What this planner has accumulated (a checkpoint)."""
        out: dict[str, FloatArray] = {"J": self.J}
        if self.start is not None:
            out["start"] = self.start
        if self._last is not None:
            out["last_f"], out["last_p"] = self._last
        return out

    def restore(self, state: dict[str, FloatArray]) -> None:
        """Carry on from :meth:`state`."""
        J = np.asarray(state.get("J", self.J), dtype=float)
        if J.shape != self.J.shape:
            raise ValueError(f"checkpoint J: shape {J.shape}, this planner's is {self.J.shape}")
        self.J = J
        if "start" in state:
            self.start = _points(state["start"], "start")
        if "last_f" in state and "last_p" in state:
            self._last = (np.asarray(state["last_f"], dtype=float), _points(state["last_p"], "last_p"))
