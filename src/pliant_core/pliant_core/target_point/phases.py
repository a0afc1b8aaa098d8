"""The target-point task's sequence: plan → place → arm → settle → move → done.

Shared by the ``target_planner`` node and the experiment mode.

:class:`TargetTask` holds the plan, the reference line, the metrics and the trace, and decides:

- **plan** (:meth:`make_plan`): the three optimal contacts for moving the target from where
  it is to the goal (push directions = inward normals of the measured boundary);
- **start** (:meth:`start_check`): once the three fingers stand at the planned points and
  every finger's controller is armed (it holds the plan and a measurement). Without all
  three armed within ``arm_timeout_s`` of the placement, the task fails and names them;
- **settle and move** (:meth:`start`, :meth:`reference`): the reference is the start point
  for ``settle_s``, then the straight line to the goal at ``speed``;
- **done** (:meth:`finished`): ``task_duration_s`` after the motion began.

The caller feeds it what it sees (:meth:`observe_target`, :meth:`observe_port`,
:meth:`observe_contacts`) and keeps its :meth:`state` in a checkpoint. A respawned planner
goes on from :meth:`from_state`: the same plan and the same reference, not a new plan from the
displaced object.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
from numpy.typing import NDArray

from pliant_core import checkpoint
from pliant_core.errors import ConfigError
from pliant_core.params import Values
from pliant_core.target_point.contacts import ContactPlan
from pliant_core.target_point.control import LineTrajectory
from pliant_core.target_point.task import TargetMetrics, TargetTrace, plan_contacts, plan_from_state, plan_state

FloatArray = NDArray[np.float64]
PLACED_TOLERANCE_M = 1e-3  # a finger this close to its planned point is placed


class TargetTask:
    """The task's plan, reference, metrics and trace, and its phase decisions (module text)."""

    def __init__(self, params: Values) -> None:
        """``params``: the target planner's (PLANNER_PARAMS, resolved)."""
        self.p = params
        self.goal = np.asarray(params["goal"], dtype=float)
        if self.goal.shape != (2,) or not np.all(np.isfinite(self.goal)):
            raise ConfigError(f"goal must be [x, y] m, got {params['goal']!r}")
        self.plan: ContactPlan | None = None
        self.traj: LineTrajectory | None = None
        self.metrics: TargetMetrics | None = None
        self.trace: TargetTrace | None = None
        self.armed: set[int] = set()  # fingers whose controller has the plan and a measurement
        self.placed_at: float | None = None  # steady time the fingers were first seen placed
        self.done = False

    @property
    def phase(self) -> str:
        """Where the task is: ``planning``, ``placing``, ``moving`` or ``done``.

        ``placing``: planned, fingers not all placed and armed yet; ``moving``: the reference
        runs (settling at the start, then along the line).
        """
        if self.done:
            return "done"
        if self.plan is None:
            return "planning"
        return "placing" if self.traj is None else "moving"

    # ------------------------------------------------------------------ the sequence
    def make_plan(self, boundary: FloatArray, normals: FloatArray, target: FloatArray) -> ContactPlan:
        """Plan the contacts (PlanningError / ConfigError when there is none)."""
        self.plan = plan_contacts(boundary, normals, target, self.goal, min_separation=self.p.min_separation)
        return self.plan

    def placed(self, positions: FloatArray) -> bool:
        """Whether three fingers stand at the planned points."""
        pos = np.asarray(positions, dtype=float)
        return (self.plan is not None and pos.shape == (3, 2)
                and float(np.max(np.linalg.norm(pos - self.plan.points, axis=1))) < PLACED_TOLERANCE_M)

    def arm(self, finger: int) -> bool:
        """Finger ``finger``'s controller reported (its first port); True when newly armed."""
        if self.plan is None or finger in self.armed:
            return False
        self.armed.add(finger)
        return True

    def start_check(self, positions: FloatArray, steady: float) -> str:
        """Whether to start, with the fingers at ``positions`` at steady time ``steady``.

        Returns:
            ``start`` (placed and all armed), ``wait``, or ``timeout`` (placed, not all armed
            within arm_timeout_s).
        """
        if self.traj is not None or not self.placed(positions):
            return "wait"
        if self.placed_at is None:
            self.placed_at = steady
        if len(self.armed) == 3:
            return "start"
        return "timeout" if steady - self.placed_at > self.p.arm_timeout_s else "wait"

    def missing(self) -> list[int]:
        """The fingers whose controller has not reported."""
        return sorted({0, 1, 2} - self.armed)

    def waited_s(self, steady: float) -> float:
        """Steady time since the fingers were first seen placed, s (0 before)."""
        return 0.0 if self.placed_at is None else steady - self.placed_at

    def start(self, now: float, target: FloatArray, boundary: FloatArray, *, label: str = "target") -> float:
        """Start the reference at time ``now`` from where the target is.

        Returns:
            When the motion begins: ``now`` + settle_s.
        """
        assert self.plan is not None
        t0: float = now + self.p.settle_s
        start = np.asarray(target, dtype=float).copy()
        self.traj = LineTrajectory(start=(float(start[0]), float(start[1])),
                                   goal=(float(self.goal[0]), float(self.goal[1])), speed=self.p.speed,
                                   t0=t0)
        self.metrics = TargetMetrics(goal=self.goal, t0=t0, start=start)
        self.trace = TargetTrace(label=label, boundary_initial=np.asarray(boundary, dtype=float),
                                 contacts=self.plan.points, directions=self.plan.directions, start=start,
                                 goal=self.goal)
        return t0

    def reference(self, t: float) -> tuple[FloatArray, FloatArray]:
        """(position, velocity) of the reference at time t."""
        assert self.traj is not None
        x_d, v_d = self.traj.at(t)
        return np.asarray(x_d, dtype=float), np.asarray(v_d, dtype=float)

    def finished(self, t: float) -> bool:
        """The task's duration has passed since the reference started."""
        return self.traj is not None and t - self.traj.t0 >= self.p.task_duration_s

    def finish(self) -> dict[str, float]:
        """End the task: its metrics."""
        assert self.metrics is not None
        self.done = True
        return self.metrics.summary()

    # ------------------------------------------------------------------ what it sees
    def observe_target(self, t: float, x: FloatArray) -> float | None:
        """The target measured at t (the metrics and the trace, once the reference runs): the error, m."""
        if self.metrics is None or self.trace is None or self.done:
            return None
        err = self.metrics.observe_target(t, x)
        self.trace.t.append(t)
        self.trace.target.append(np.asarray(x, dtype=float))
        self.trace.desired.append(self.reference(t)[0])
        return err

    def observe_port(self, finger: int, t: float, energy: float, alpha: float, force: float) -> None:
        """A finger's port report: its observer energy (J), damping ``alpha`` and force (N)."""
        if self.metrics is None or self.trace is None or self.done:
            return
        self.metrics.observe_port(energy, force)
        self.trace.add_port(finger, t, energy, alpha, force)

    def observe_contacts(self, along: FloatArray) -> None:
        """Contact forces along the push directions, N (negative = pulling)."""
        if self.metrics is not None and not self.done:
            self.metrics.observe_contacts(along)

    # ------------------------------------------------------------------ checkpoint
    def state(self) -> dict[str, Any]:
        """The plan; once the reference runs, its line, the metrics and the trace."""
        assert self.plan is not None
        state = checkpoint.nest("plan", plan_state(self.plan))
        if self.traj is not None and self.metrics is not None and self.trace is not None:
            state.update({"traj.start": self.traj.start, "traj.goal": self.traj.goal, "traj.speed": self.traj.speed,
                          "traj.t0": self.traj.t0, **checkpoint.nest("metrics", self.metrics.state()),
                          **checkpoint.nest("trace", self.trace.state())})
        return state

    def restore(self, state: Mapping[str, Any]) -> None:
        """Go on from :meth:`state`.

        Raises:
            KeyError, ValueError, TypeError, ConfigError: the state is not usable; nothing is
                changed then.
        """
        plan = plan_from_state(checkpoint.sub(state, "plan"))
        traj = metrics = trace = None
        if "traj.t0" in state:
            traj = LineTrajectory(start=tuple(np.asarray(state["traj.start"], dtype=float).tolist()),
                                  goal=tuple(np.asarray(state["traj.goal"], dtype=float).tolist()),
                                  speed=float(state["traj.speed"]), t0=float(state["traj.t0"]))
            metrics = TargetMetrics.from_state(checkpoint.sub(state, "metrics"))
            trace = TargetTrace.from_state(checkpoint.sub(state, "trace"))
        self.plan, self.traj, self.metrics, self.trace = plan, traj, metrics, trace
