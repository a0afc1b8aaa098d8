"""Dynamics of the mass–spring–damper object coupled to point-robot fingers.

    m_i p̈_i = Σ_j [k_ij (|p_j − p_i| − l0_ij) + c_ij (ṗ_j − ṗ_i)·e_ij] e_ij − c_g ṗ_i + f_i^contact

Each spring is a Kelvin–Voigt element; an optional Maxwell branch (spring k_m in series with
a dashpot c_m, in parallel with it: a standard linear solid) gives creep and relaxation.
Each finger is a point robot (mass m_f) coupled to one boundary node, either *attached*
(bilateral and rigid: finger and node move as one particle of mass m_node + m_f, and the
contact force is the part of the actuator force that reaches the object) or *pushing*
(a separate particle with a unilateral penalty contact: force only along the inward normal
at rest, zero when separated, never pulling). A finger takes a position target (its own servo: PD with a
force limit) or a force command; its speed is limited.

Integrators: semi-implicit (symplectic) Euler, refused with :class:`StabilityError` when dt
exceeds the bound from Gershgorin's theorem on the stiffness and damping; or linearised
backward Euler (one Newton step, sparse solve) for stiff objects and large steps — its
Jacobian's sparsity built once, the Jacobian and its factorization reused for up to
``IMPLICIT_REFRESH_STEPS`` steps while no contact or servo switches (a test holds it as close
to the physics as a fresh one each step).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray
from scipy.sparse.linalg import splu

try:  # the C kernel behind ``csr @ vector``, called directly to skip ~8 µs of dispatch per call
    from scipy.sparse._sparsetools import csr_matvec as _csr_matvec
except ImportError:  # pragma: no cover - other SciPy layouts
    _csr_matvec = None

from pliant_core.deformable.mesh import Mesh
from pliant_core.errors import ConfigError, InputError, StabilityError

FloatArray = NDArray[np.float64]
INTEGRATORS = ("semi_implicit", "implicit")
# Steps an implicit step reuses its Jacobian and factorization for (see Simulator._step_implicit).
IMPLICIT_REFRESH_STEPS = 25
CONTACT_MODES = ("attached", "pushing")


class _Matvec:
    """y = A @ x for a fixed CSR matrix, into a caller's buffer."""

    def __init__(self, a: sp.csr_matrix) -> None:
        self.a = sp.csr_matrix(a, dtype=np.float64)
        self.a.sort_indices()
        self.shape = self.a.shape
        self.indptr = self.a.indptr.astype(np.int32 if self.a.indptr.dtype == np.int32 else np.int64)
        self.indices = self.a.indices
        self.data = self.a.data

    def __call__(self, x: FloatArray, out: FloatArray) -> FloatArray:
        if _csr_matvec is None:
            out[:] = self.a @ x
            return out
        out.fill(0.0)
        _csr_matvec(self.shape[0], self.shape[1], self.indptr, self.indices, self.data, x, out)
        return out


def _pos(name: str, v: float, *, zero: bool = False) -> None:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0 or (v == 0 and not zero):
        raise ConfigError(f"{name} must be a finite number {'>=' if zero else '>'} 0, got {v!r}")


@dataclass(frozen=True)
class ModelConfig:
    """Material and integration settings (SI units)."""

    stiffness: float = 50.0           # N/m, every spring (times its region scale)
    damping: float = 0.1              # N·s/m, Kelvin–Voigt dashpot of every spring
    total_mass: float = 0.5           # kg, spread evenly over the mesh points
    ground_damping: float = 0.05      # N·s/m per point (friction with the support)
    maxwell_stiffness: float = 0.0    # N/m, rheological branch (0 = none)
    maxwell_damping: float = 1.0      # N·s/m, dashpot of that branch
    dt: float = 4e-3                  # s, integration step
    integrator: str = "semi_implicit"

    def __post_init__(self) -> None:
        _pos("stiffness", self.stiffness)
        _pos("damping", self.damping, zero=True)
        _pos("total_mass", self.total_mass)
        _pos("ground_damping", self.ground_damping, zero=True)
        _pos("maxwell_stiffness", self.maxwell_stiffness, zero=True)
        _pos("maxwell_damping", self.maxwell_damping)
        _pos("dt", self.dt)
        if self.integrator not in INTEGRATORS:
            raise ConfigError(f"integrator {self.integrator!r} not in {INTEGRATORS}")


@dataclass(frozen=True)
class FingerConfig:
    """One finger: a point robot coupled to boundary point ``node``."""

    node: int
    mode: str = "attached"
    mass: float = 0.05                # kg
    contact_stiffness: float = 300.0  # N/m, pushing contacts only (attached ones are rigid)
    contact_damping: float = 0.5      # N·s/m, pushing contacts only
    force_limit: float = 10.0         # N, actuator force (servo output or force command)
    speed_limit: float = 0.2          # m/s
    servo_kp: float = 100.0           # N/m, position servo (position-target mode)
    servo_kd: float = 4.0             # N·s/m
    friction: float = 0.5             # N·s/m, viscous friction of the finger
    reach: float = 0.1                # m, farthest position target from the finger's rest point
    gap: float = 0.0                  # m, start this far outside the node (pushing fingers)

    def __post_init__(self) -> None:
        if isinstance(self.node, bool) or not isinstance(self.node, int) or self.node < 0:
            raise ConfigError(f"finger.node must be a boundary index >= 0, got {self.node!r}")
        if self.mode not in CONTACT_MODES:
            raise ConfigError(f"finger.mode {self.mode!r} not in {CONTACT_MODES}")
        for name in ("mass", "contact_stiffness", "force_limit", "speed_limit", "reach"):
            _pos(f"finger.{name}", getattr(self, name))
        for name in ("contact_damping", "servo_kp", "servo_kd", "friction", "gap"):
            _pos(f"finger.{name}", getattr(self, name), zero=True)


@dataclass
class SimState:
    """Everything that evolves: particle positions and velocities, Maxwell strains, inputs."""

    t: float
    xv: FloatArray         # (4, n_points + n_pushing_fingers): rows x, y (m), vx, vy (m/s)
    q: FloatArray          # (n_springs,) m, dashpot extension of the Maxwell branches
    inputs: FloatArray     # (n_fingers, 2): position target (m) or force (N), per input_mode
    force_mode: NDArray[np.bool_]      # (n_fingers,) True: inputs are forces
    last_command_t: FloatArray         # (n_fingers,) s, sim time of the last accepted command
    held: NDArray[np.bool_]            # (n_fingers,) holding position after a command timeout

    @property
    def x(self) -> FloatArray:
        """Positions, (N, 2) m — a view: writing to it moves the particles."""
        return self.xv[:2].T

    @property
    def v(self) -> FloatArray:
        """Velocities, (N, 2) m/s — a view."""
        return self.xv[2:].T

    def copy(self) -> SimState:
        """A deep copy (no array shared)."""
        return SimState(self.t, self.xv.copy(), self.q.copy(), self.inputs.copy(),
                        self.force_mode.copy(), self.last_command_t.copy(), self.held.copy())


class Simulator:
    """The object plus its fingers, stepped at a fixed ``dt``."""

    def __init__(self, mesh: Mesh, config: ModelConfig | None = None, fingers: Sequence[FingerConfig] = (),
                 *, target_point: tuple[float, float] | None = None, command_timeout_s: float = 0.0) -> None:
        self.mesh = mesh
        self.cfg = config or ModelConfig()
        self.fingers = tuple(fingers)
        _pos("command_timeout_s", command_timeout_s, zero=True)
        self.command_timeout_s = command_timeout_s
        n, nf = mesh.n_points, len(self.fingers)
        self.n, self.nf = n, nf
        nodes = [f.node for f in self.fingers]
        for f in self.fingers:
            if f.node >= mesh.n_boundary:
                raise ConfigError(f"finger.node {f.node} is not a boundary point (0..{mesh.n_boundary - 1})")
        if len(set(nodes)) != len(nodes):
            raise ConfigError("two fingers are on the same boundary point")
        def fa(name: str) -> FloatArray:
            return np.array([getattr(f, name) for f in self.fingers], dtype=float)

        self.contact_nodes = np.asarray(nodes, dtype=np.int64)
        self.normals = mesh.inward_normals()[self.contact_nodes] if nf else np.zeros((0, 2))
        self.pushing = np.array([f.mode == "pushing" for f in self.fingers], dtype=bool)
        self.push = np.flatnonzero(self.pushing)
        self.att = np.flatnonzero(~self.pushing)
        self.n_particles = n + self.push.size
        # Particle that carries each finger: its own for a pushing finger, the node for an attached one.
        self.fp = self.contact_nodes.copy()
        self.fp[self.push] = n + np.arange(self.push.size)
        self.kc, self.cc = fa("contact_stiffness"), fa("contact_damping")
        self.fmax, self.vmax = fa("force_limit"), fa("speed_limit")
        self.kp, self.kd, self.cf, self.reach = fa("servo_kp"), fa("servo_kd"), fa("friction"), fa("reach")
        self.m_finger = fa("mass")
        self.fmax2 = self.fmax**2
        self.vmax2 = self.vmax**2
        self._any_force = False
        self._att_nodes = self.contact_nodes[self.att]
        m_att = self.m_finger[self.att]
        self._w_drive = (self.cfg.total_mass / n) / (self.cfg.total_mass / n + m_att)
        self._w_internal = m_att / (self.cfg.total_mass / n + m_att)

        self.i = mesh.springs[:, 0].copy()
        self.j = mesh.springs[:, 1].copy()
        self.l0 = mesh.rest_lengths()
        self.k = self.cfg.stiffness * mesh.spring_k_scale
        self.c = self.cfg.damping * mesh.spring_c_scale
        self.km = self.cfg.maxwell_stiffness * mesh.spring_k_scale
        self.maxwell = self.cfg.maxwell_stiffness > 0
        self.relax = math.exp(-self.cfg.dt * self.cfg.maxwell_stiffness / self.cfg.maxwell_damping)
        self.m_node = self.cfg.total_mass / n
        mass = np.full(self.n_particles, self.m_node)
        mass[self.contact_nodes[self.att]] += self.m_finger[self.att]
        mass[n:] = self.m_finger[self.push]
        self.mass = mass
        self.inv_m = 1.0 / mass
        self._dt_inv_m = self.cfg.dt * self.inv_m
        self.cg = np.zeros(self.n_particles)
        self.cg[:n] = self.cfg.ground_damping
        s = mesh.n_springs
        N = self.n_particles
        # Incidence: particle forces = A @ (spring force vectors); +e pulls i toward j under tension.
        self.A = sp.csr_matrix(
            (np.concatenate([np.ones(s), -np.ones(s)]), (np.concatenate([self.i, self.j]), np.tile(np.arange(s), 2))),
            shape=(N, s),
        )
        self.Bt = sp.csr_matrix(-self.A.T)  # (s, N): spring vectors x_j − x_i
        # Block-diagonal copies act on all rows of the (4, N) state at once: one C call each.
        self._Bt4 = _Matvec(sp.block_diag([self.Bt] * 4, format="csr"))
        self._A2 = _Matvec(sp.block_diag([self.A] * 2, format="csr"))
        self._buf = np.empty((8, s))
        self._F = np.empty((2, N))
        self.rest_x = mesh.points.copy()
        if target_point is not None:
            self.target_tri, self.target_w = mesh.locate(target_point)
        else:
            self.target_tri, self.target_w = -1, np.zeros(3)
        self._fc = np.zeros((nf, 2))
        self._rest_contact = self.rest_x[self.contact_nodes]  # (nf, 2): each finger's rest point
        self.dt_limit = self.stable_dt()
        if self.cfg.integrator == "semi_implicit" and self.cfg.dt >= self.dt_limit:
            raise StabilityError(
                f"dt = {self.cfg.dt:g} s is not stable for semi-implicit Euler: it must be < {self.dt_limit:.3g} s "
                f"(Gershgorin bound on stiffness and damping); lower dt or use integrator: implicit"
            )
        self.state = self.initial_state()
        self._refresh_inputs()
        self.forces(self.state.xv, self.state.q)

    # ---------------------------------------------------------------- set-up
    def initial_state(self) -> SimState:
        """The object at rest at its mesh, each pushing finger its gap away from its point."""
        x = np.vstack([self.mesh.points, self.mesh.points[self.contact_nodes[self.push]]])
        if self.push.size:
            gaps = np.array([self.fingers[k].gap for k in self.push])
            x[self.n:] -= gaps[:, None] * self.normals[self.push]
        nf = self.nf
        xv = np.zeros((4, x.shape[0]))
        xv[:2] = x.T
        return SimState(t=0.0, xv=xv, q=np.zeros(self.mesh.n_springs),
                        inputs=x[self.fp].copy(), force_mode=np.zeros(nf, dtype=bool),
                        last_command_t=np.zeros(nf), held=np.zeros(nf, dtype=bool))

    def reset(self) -> None:
        """Back to the initial state, with no finger commanded."""
        self.state = self.initial_state()
        self.reset_inputs()

    @property
    def finger_nodes(self) -> list[int]:
        """The boundary point each finger is at, in finger order."""
        return [f.node for f in self.fingers]

    def snapshot(self) -> dict[str, Any]:
        """The evolving state and the fingers' boundary points, as arrays (a checkpoint)."""
        s = self.state
        return {"t": s.t, "xv": s.xv, "q": s.q, "inputs": s.inputs, "force_mode": s.force_mode,
                "last_command_t": s.last_command_t, "held": s.held,
                "finger_nodes": np.array(self.finger_nodes, dtype=np.int64)}

    def restore(self, snap: Mapping[str, Any], t: float | None = None) -> None:
        """Take a :meth:`snapshot` of this object with these fingers (shapes checked).

        At sim time ``t`` (default: the snapshot's). The fingers hold where they are until their next
        command: a restored simulator never acts on a command it did not receive.
        """
        nodes = [int(v) for v in np.asarray(snap["finger_nodes"]).reshape(-1)]
        if nodes != self.finger_nodes:
            raise ValueError(f"snapshot fingers at {nodes}, this simulator's at {self.finger_nodes}")
        ref = self.state
        arrays = {k: np.array(snap[k], dtype=getattr(ref, k).dtype) for k in
                  ("xv", "q", "inputs", "force_mode", "last_command_t", "held")}
        for k, a in arrays.items():
            if a.shape != getattr(ref, k).shape:
                raise ValueError(f"snapshot {k}: shape {a.shape}, this simulator's is {getattr(ref, k).shape}")
        if not (np.all(np.isfinite(arrays["xv"])) and np.all(np.isfinite(arrays["q"]))):
            raise ValueError("snapshot state not finite")
        t_new = float(snap["t"]) if t is None else float(t)
        self.state = SimState(t_new, arrays["xv"], arrays["q"], arrays["inputs"], arrays["force_mode"],
                              np.full_like(arrays["last_command_t"], t_new), arrays["held"])
        self.reset_inputs()
        if self.nf:
            self.hold(range(self.nf))

    def reset_inputs(self) -> None:
        """Refresh what is derived from the state's inputs (after the state was edited)."""
        # The implicit step's Jacobian and factorization belong to the old state.
        self._lu: Any = None
        self._lu_pattern = b""
        self._lu_age = 0
        self._refresh_inputs()
        self.forces(self.state.xv, self.state.q)

    def _refresh_inputs(self) -> None:
        # What the force computation derives from the inputs: done once per step, not once per
        # command (a simulator of 36 finger nodes takes 3,600 commands a second).
        self._any_force = bool(self.state.force_mode.any())
        self._inT = np.ascontiguousarray(self.state.inputs.T)
        self._inputs_changed = False

    def stable_dt(self) -> float:
        """Largest semi-implicit Euler step: ω²dt² + 2γdt < 4 with Gershgorin bounds on ω², γ."""
        N = self.n_particles
        ksum = (np.bincount(self.i, self.k + self.km, N) + np.bincount(self.j, self.k + self.km, N)).astype(float)
        csum: FloatArray = np.bincount(self.i, self.c, N) + np.bincount(self.j, self.c, N) + self.cg
        if self.nf:
            p, nodes = self.push, self.contact_nodes[self.push]
            np.add.at(ksum, nodes, self.kc[p])
            np.add.at(csum, nodes, self.cc[p])
            ksum[self.fp[p]] += self.kc[p]
            csum[self.fp[p]] += self.cc[p]
            # The servo is a spring to ground (kp) and a damper (kd): half the Gershgorin weight.
            ksum[self.fp] += 0.5 * self.kp
            csum[self.fp] += self.kd + self.cf
        w2 = float(np.max(2.0 * ksum * self.inv_m))
        g = float(np.max(csum * self.inv_m))
        if w2 <= 0:
            return math.inf
        return (-g + math.sqrt(g * g + 4.0 * w2)) / w2

    # ---------------------------------------------------------------- inputs
    def _finger_ids(self, fingers: Sequence[int]) -> NDArray[np.int64]:
        ids = np.asarray(fingers, dtype=np.int64).reshape(-1)
        listed = ids.tolist()  # plain Python: a command names one to a few dozen fingers
        if listed and (min(listed) < 0 or max(listed) >= self.nf):
            raise InputError(f"finger index out of range 0..{self.nf - 1}: {listed}")
        if len(set(listed)) != len(listed):
            raise InputError(f"finger index repeated in one command: {listed}")
        return ids

    @staticmethod
    def _values(values: FloatArray | Sequence[Sequence[float]], ids: NDArray[np.int64], what: str) -> FloatArray:
        arr = np.asarray(values, dtype=float)
        if arr.shape != (ids.size, 2):
            raise InputError(f"{what}: expected shape ({ids.size}, 2), got {arr.shape}")
        return arr

    @staticmethod
    def _finite(arr: FloatArray, what: str) -> None:
        if not np.isfinite(arr).all():
            raise InputError(f"{what}: NaN or infinite value")

    def set_position_targets(self, fingers: Sequence[int], targets: FloatArray | Sequence[Sequence[float]]) -> None:
        """Position targets (m, object frame); beyond a finger's reach → InputError, nothing changes."""
        ids = self._finger_ids(fingers)
        arr = self._values(targets, ids, "position target")
        d = arr - self._rest_contact[ids]
        dist = np.hypot(d[:, 0], d[:, 1])
        ok = dist <= self.reach[ids]  # False for NaN too: one test for both (every command)
        if not ok.all():
            self._finite(arr, "position target")
            k = int(np.flatnonzero(~ok)[0])
            raise InputError(f"position target of finger {int(ids[k])} is {dist[k]:.4g} m from its rest point; "
                             f"reach is {self.reach[ids][k]:.4g} m")
        self._accept(ids, arr, force=False)

    def set_forces(self, fingers: Sequence[int], forces: FloatArray | Sequence[Sequence[float]]) -> None:
        """Actuator forces (N); beyond a finger's force limit → InputError, nothing changes."""
        ids = self._finger_ids(fingers)
        arr = self._values(forces, ids, "force command")
        mag = np.hypot(arr[:, 0], arr[:, 1])
        ok = mag <= self.fmax[ids] * (1 + 1e-12)  # False for NaN too
        if not ok.all():
            self._finite(arr, "force command")
            k = int(np.flatnonzero(~ok)[0])
            raise InputError(f"force command of finger {int(ids[k])} is {mag[k]:.4g} N; "
                             f"limit {self.fmax[ids][k]:.4g} N")
        self._accept(ids, arr, force=True)

    def _accept(self, ids: NDArray[np.int64], values: FloatArray, *, force: bool) -> None:
        s = self.state
        s.inputs[ids] = values
        s.force_mode[ids] = force
        s.held[ids] = False
        s.last_command_t[ids] = s.t
        self._inputs_changed = True

    def hold(self, fingers: Sequence[int]) -> None:
        """Hold the fingers where they are (position targets at their current positions)."""
        ids = self._finger_ids(fingers)
        s = self.state
        s.inputs[ids] = s.x[self.fp[ids]]
        s.force_mode[ids] = False
        s.held[ids] = True
        self._inputs_changed = True

    # ---------------------------------------------------------------- forces
    def _actuation(self, g: FloatArray) -> tuple[FloatArray, NDArray[np.bool_]]:
        """Finger actuator forces (2, nf) N from finger states ``g`` (4, nf), and which saturate.

        Position servo: PD to the target; both modes limited to the force limit.
        """
        s = self.state
        if self._inputs_changed:
            self._refresh_inputs()
        u = self.kp * (self._inT - g[:2]) - self.kd * g[2:]
        if self._any_force:
            u = np.where(s.force_mode, self._inT, u)
        mag2 = u[0] * u[0] + u[1] * u[1]
        sat = mag2 > self.fmax2
        if sat.any():
            u[:, sat] *= self.fmax[sat] / np.sqrt(mag2[sat])
        return u, sat

    def _push_contact(self, x: FloatArray, v: FloatArray) -> tuple[FloatArray, NDArray[np.bool_]]:
        """Force each pushing finger applies on its node (N, along the inward normal, ≥ 0)."""
        p = self.push
        nodes, parts, nrm = self.contact_nodes[p], self.fp[p], self.normals[p]
        d = x[parts] - x[nodes]
        dv = v[parts] - v[nodes]
        pen = d[:, 0] * nrm[:, 0] + d[:, 1] * nrm[:, 1]
        rate = dv[:, 0] * nrm[:, 0] + dv[:, 1] * nrm[:, 1]
        closed = pen > 0
        fn = np.where(closed, np.maximum(self.kc[p] * pen + self.cc[p] * rate, 0.0), 0.0)
        return fn[:, None] * nrm, closed

    def _spring_forces(self, xv: FloatArray, q: FloatArray) -> FloatArray:
        """Spring and dashpot forces on every particle, (2, N) N. Vectorised, no temporaries."""
        b = self._buf
        dx, dy, dvx, dvy, L, t1, t2 = b[0], b[1], b[2], b[3], b[4], b[5], b[6]  # b[6:8] reused below
        self._Bt4(xv.reshape(-1), b[:4].reshape(-1))
        np.multiply(dx, dx, out=t1)
        np.multiply(dy, dy, out=t2)
        np.add(t1, t2, out=t1)
        np.sqrt(t1, out=L)
        np.multiply(dvx, dx, out=t1)
        np.multiply(dvy, dy, out=t2)
        np.add(t1, t2, out=t1)
        np.divide(t1, L, out=t1)
        np.multiply(t1, self.c, out=t1)          # dashpot: c (ṗ_j − ṗ_i)·e
        np.subtract(L, self.l0, out=t2)
        if self.maxwell:
            b[7] = t2 - q
            b[7] *= self.km
            t1 += b[7]  # Maxwell branch: k_m (|d| − l0 − q)
        np.multiply(t2, self.k, out=t2)          # spring: k (|d| − l0)
        np.add(t1, t2, out=t1)
        np.divide(t1, L, out=t1)                 # force per unit length: f / |d|
        F = self._F
        np.multiply(t1, dx, out=b[6])
        np.multiply(t1, dy, out=b[7])
        self._A2(b[6:8].reshape(-1), F.reshape(-1))
        F -= self.cg * xv[2:]
        return F

    def forces(self, xv: FloatArray, q: FloatArray) -> FloatArray:
        """Total force on every particle, (N, 2) N; also records the contact forces."""
        F = self._spring_forces(xv, q)
        if self.nf:
            g = xv[:, self.fp]
            u, _ = self._actuation(g)
            drive = u - self.cf * g[2:]
            if self.push.size:
                p = self.push
                fc, _ = self._push_contact(xv[:2].T, xv[2:].T)
                np.add.at(F.T, self.contact_nodes[p], fc)
                F[:, self.fp[p]] += drive[:, p] - fc.T
                self._fc[p] = fc
            if self.att.size:
                internal = F[:, self._att_nodes]
                da = drive[:, self.att]
                self._att_last = (internal, da)  # contact forces are derived on demand
                F[:, self._att_nodes] = internal + da
        return F.T

    # ---------------------------------------------------------------- stepping
    def step(self, n_steps: int = 1) -> None:
        """Advance ``n_steps`` steps of dt with the integrator configured."""
        advance = self._step_implicit if self.cfg.integrator == "implicit" else self._step_explicit
        if self.command_timeout_s > 0 and self.nf:
            for _ in range(n_steps):
                self._apply_timeouts()
                advance()
        else:
            for _ in range(n_steps):
                advance()

    def _apply_timeouts(self) -> None:
        s = self.state
        stale = np.flatnonzero(~s.held & (s.t - s.last_command_t > self.command_timeout_s))
        if stale.size:
            self.hold(stale.tolist())

    def _limit_finger_speed(self, xv: FloatArray) -> None:
        if self.nf:
            vf = xv[2:, self.fp]
            sq = vf[0] * vf[0] + vf[1] * vf[1]
            fast = sq > self.vmax2
            if fast.any():
                xv[2:, self.fp[fast]] = vf[:, fast] * (self.vmax[fast] / np.sqrt(sq[fast]))

    def _update_maxwell(self, xv: FloatArray) -> None:
        if self.maxwell:
            dx, dy = self.Bt @ xv[0], self.Bt @ xv[1]
            ext = np.sqrt(dx * dx + dy * dy) - self.l0
            self.state.q = ext + (self.state.q - ext) * self.relax

    def _step_explicit(self) -> None:
        s, dt = self.state, self.cfg.dt
        xv = s.xv
        F = self.forces(xv, s.q).T if self.nf else self._spring_forces(xv, s.q)
        F *= self._dt_inv_m
        xv[2:] += F
        self._limit_finger_speed(xv)
        xv[:2] += dt * xv[2:]
        self._update_maxwell(xv)
        s.t += dt

    def _implicit_layout(self) -> dict[str, Any]:
        """The Jacobians' sparsity, fixed for this object and its fingers.

        Every 2×2 block a spring, a pushing contact (open or closed) or a finger servo contributes, plus the
        diagonal, in one raw order; ``inv`` maps each raw entry onto its place in the CSR
        arrays (duplicates summed). Built once: the step then only computes values.
        """
        lay: dict[str, Any] | None = getattr(self, "_layout", None)
        if lay is not None:
            return lay
        pairs: list[tuple[NDArray[np.int64], NDArray[np.int64]]] = [(self.i, self.i), (self.j, self.j),
                                                                     (self.i, self.j), (self.j, self.i)]
        if self.nf and self.push.size:
            a, bb = self.contact_nodes[self.push], self.fp[self.push]
            pairs += [(a, a), (bb, bb), (a, bb), (bb, a)]
        if self.nf:
            pairs.append((self.fp, self.fp))
        rows, cols = [], []
        for ra, ca in pairs:
            for r in range(2):
                for c in range(2):
                    rows.append(2 * ra + r)
                    cols.append(2 * ca + c)
        n2 = 2 * self.n_particles
        diag = np.arange(n2)
        rows.append(diag)
        cols.append(diag)
        r_all, c_all = np.concatenate(rows), np.concatenate(cols)
        keys, inv = np.unique(r_all * n2 + c_all, return_inverse=True)
        ur, uc = keys // n2, keys % n2
        indptr = np.searchsorted(ur, np.arange(n2 + 1))
        dpos = inv[-n2:]  # where each diagonal entry lives
        lay = {"inv": inv, "indices": uc.astype(np.int32), "indptr": indptr.astype(np.int32), "nnz": len(keys),
               "n2": n2, "dpos": dpos, "mdiag": np.repeat(self.mass, 2), "cdiag": np.repeat(self.cg, 2)}
        self._layout = lay
        return lay

    def _jacobian_data(self, x: FloatArray, v: FloatArray) -> tuple[FloatArray, FloatArray]:
        """∂F/∂x and ∂F/∂v as data arrays of :meth:`_implicit_layout`.

        Maxwell dashpots are frozen over the step.
        """
        lay = self._implicit_layout()
        d = x[self.j] - x[self.i]
        L = np.sqrt(d[:, 0] ** 2 + d[:, 1] ** 2)
        e = d / L[:, None]
        eet = e[:, :, None] * e[:, None, :]
        eye = np.eye(2)[None]
        geo = (self.k * np.maximum(1.0 - self.l0 / L, 0.0))[:, None, None] * (eye - eet)
        ks = (self.k + self.km)[:, None, None] * eet + geo
        cs = self.c[:, None, None] * eet
        kv: list[FloatArray] = []
        cv: list[FloatArray] = []

        def add(kb: FloatArray, cb: FloatArray) -> None:
            for r in range(2):
                for c in range(2):
                    kv.append(kb[:, r, c])
                    cv.append(cb[:, r, c])

        for sign in (-1.0, -1.0, 1.0, 1.0):
            add(sign * ks, sign * cs)
        if self.nf:
            if self.push.size:
                p = self.push
                _, closed = self._push_contact(x, v)
                nrm = self.normals[p]
                blk = np.where(closed[:, None, None], nrm[:, :, None] * nrm[:, None, :], 0.0)
                kc, cc = self.kc[p][:, None, None] * blk, self.cc[p][:, None, None] * blk
                for sign in (-1.0, -1.0, 1.0, 1.0):
                    add(sign * kc, sign * cc)
            g = np.vstack([x[self.fp].T, v[self.fp].T])
            _, sat = self._actuation(g)
            servo = ~self.state.force_mode & ~sat
            add(-np.where(servo, self.kp, 0.0)[:, None, None] * eye,
                -(np.where(servo, self.kd, 0.0) + self.cf)[:, None, None] * eye)
        n2 = lay["n2"]
        kv.append(np.zeros(n2))
        cv.append(-lay["cdiag"])
        K = np.bincount(lay["inv"], weights=np.concatenate(kv), minlength=lay["nnz"]).astype(float, copy=False)
        D = np.bincount(lay["inv"], weights=np.concatenate(cv), minlength=lay["nnz"]).astype(float, copy=False)
        return K, D

    def _jacobians(self, x: FloatArray, v: FloatArray) -> tuple[sp.csr_matrix, sp.csr_matrix]:
        """∂F/∂x and ∂F/∂v (2N × 2N, sparse), Maxwell dashpots frozen over the step."""
        lay = self._implicit_layout()
        K, D = self._jacobian_data(x, v)
        shape = (lay["n2"], lay["n2"])
        return (sp.csr_matrix((K, lay["indices"], lay["indptr"]), shape=shape),
                sp.csr_matrix((D, lay["indices"], lay["indptr"]), shape=shape))

    def _jacobian_pattern(self, x: FloatArray, v: FloatArray) -> bytes:
        """What switches the Jacobian discontinuously: contacts open or closed, servos saturated."""
        if not self.nf:
            return b""
        closed = self._push_contact(x, v)[1] if self.push.size else np.zeros(0, bool)
        g = np.vstack([x[self.fp].T, v[self.fp].T])
        sat = self._actuation(g)[1]
        return closed.tobytes() + sat.tobytes() + self.state.force_mode.tobytes()

    def _step_implicit(self) -> None:
        """Linearised backward Euler, (M − dt·D − dt²·K) Δv = dt·(F + dt·K·v).

        K and D are the force Jacobians. They and the factorization of the matrix are reused for up to
        ``IMPLICIT_REFRESH_STEPS`` steps while no contact opens or closes and no servo saturates
        or comes back (a linearly implicit "W" step: the Jacobian only shapes the step's
        stability, F is exact every step); at n_boundary 144 a fresh factorization is ~19 ms,
        a solve ~1 ms.
        """
        s, dt = self.state, self.cfg.dt
        F = self.forces(s.xv, s.q).reshape(-1)
        x, v2 = s.x, s.v
        pattern = self._jacobian_pattern(x, v2)
        lu = getattr(self, "_lu", None)
        if lu is None or pattern != self._lu_pattern or self._lu_age >= IMPLICIT_REFRESH_STEPS:
            lay = self._implicit_layout()
            Kd, Dd = self._jacobian_data(x, v2)
            A = -dt * Dd - dt * dt * Kd
            A[lay["dpos"]] += lay["mdiag"]
            shape = (lay["n2"], lay["n2"])
            Am = sp.csr_matrix((A, lay["indices"], lay["indptr"]), shape=shape)
            # The matrix is symmetric positive definite: a symmetric ordering, no pivoting.
            self._lu = lu = splu(Am.T.tocsc(), permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
                                 options={"SymmetricMode": True})
            self._lu_K = sp.csr_matrix((Kd, lay["indices"], lay["indptr"]), shape=shape)
            self._lu_pattern, self._lu_age = pattern, 0
        self._lu_age += 1
        v = np.ascontiguousarray(v2).reshape(-1)
        dv = lu.solve(dt * (F + dt * (self._lu_K @ v)))
        s.xv[2:] += np.asarray(dv).reshape(-1, 2).T
        self._limit_finger_speed(s.xv)
        s.xv[:2] += dt * s.xv[2:]
        self._update_maxwell(s.xv)
        s.t += dt

    # ---------------------------------------------------------------- outputs
    @property
    def t(self) -> float:
        """Sim time, s."""
        return self.state.t

    def positions(self) -> FloatArray:
        """Every mass point's position (n, 2) m, boundary first (a copy)."""
        return np.array(self.state.x[: self.n])

    def velocities(self) -> FloatArray:
        """Every mass point's velocity (n, 2) m/s (a copy)."""
        return np.array(self.state.v[: self.n])

    def boundary(self) -> FloatArray:
        """The boundary points (n_boundary, 2) m, counter-clockwise (a copy)."""
        return np.array(self.state.x[: self.mesh.n_boundary])

    def finger_positions(self) -> FloatArray:
        """Each finger's position (nf, 2) m."""
        return self.state.x[self.fp]

    def finger_velocities(self) -> FloatArray:
        """Each finger's velocity (nf, 2) m/s."""
        return self.state.v[self.fp]

    def contact_forces(self) -> FloatArray:
        """Force each finger applies on the object at the last force evaluation, N.

        A pushing finger's force is always along its inward normal and never negative.
        """
        if self.att.size:
            # Node and finger move together: the contact carries the share of the common
            # acceleration that the node's own mass needs, net of the object's internal forces.
            internal, drive = self._att_last
            self._fc[self.att] = (self._w_drive * drive - self._w_internal * internal).T
        return self._fc.copy()

    def target_position(self) -> FloatArray:
        """The target point's position (2,) m, carried by its triangle (ConfigError without one)."""
        if self.target_tri < 0:
            raise ConfigError("no target point configured")
        tri = self.mesh.triangles[self.target_tri]
        return np.asarray(self.target_w @ self.state.x[tri])

    def energies(self) -> dict[str, float]:
        """Kinetic (object and fingers), elastic (springs, Maxwell branches) and contact energy, J."""
        s = self.state
        dx, dy = self.Bt @ s.xv[0], self.Bt @ s.xv[1]
        ext = np.sqrt(dx * dx + dy * dy) - self.l0
        elastic = 0.5 * float(np.sum(self.k * ext**2)) + 0.5 * float(np.sum(self.km * (ext - s.q) ** 2))
        kinetic = 0.5 * float(np.sum(self.mass * (s.xv[2] ** 2 + s.xv[3] ** 2)))
        contact = 0.0
        if self.push.size:
            p = self.push
            dd = s.x[self.fp[p]] - s.x[self.contact_nodes[p]]
            pen = np.maximum(np.einsum("ij,ij->i", dd, self.normals[p]), 0.0)
            contact = 0.5 * float(np.sum(self.kc[p] * pen**2))
        return {"kinetic_j": kinetic, "elastic_j": elastic, "contact_j": contact,
                "total_j": kinetic + elastic + contact}

    def momentum(self) -> FloatArray:
        """Total linear momentum of object and fingers, kg·m/s."""
        return np.asarray(self.state.xv[2:] @ self.mass)
