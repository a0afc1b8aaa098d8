"""The target-point task's sequence (pliant_core.target_point.phases), as the target_planner
node and the experiment mode run it: plan → place → arm → settle → move → done."""

from __future__ import annotations

import numpy as np
import pytest

from pliant_core.deformable import disc_mesh
from pliant_core.errors import ConfigError, PlanningError
from pliant_core.params import resolve_table
from pliant_core.target_point.phases import PLACED_TOLERANCE_M, TargetTask
from pliant_core.target_point.task import PLANNER_PARAMS

MESH = disc_mesh(0.05, 36)
B, N = MESH.boundary, MESH.inward_normals()


def task(**params: object) -> TargetTask:
    return TargetTask(resolve_table(PLANNER_PARAMS, {"goal": [0.012, 0.009], **params}, "target_planner"))


def planned(**params: object) -> TargetTask:
    t = task(**params)
    t.make_plan(B, N, np.zeros(2))
    return t


def test_the_sequence_runs_plan_place_arm_settle_move_done() -> None:
    t = task(settle_s=0.5, speed=0.01, task_duration_s=2.0)
    assert t.phase == "planning" and not t.arm(0), "no plan: nobody arms"
    plan = t.make_plan(B, N, np.zeros(2))
    assert t.phase == "placing" and len(plan.indices) == 3
    away = plan.points + np.array([PLACED_TOLERANCE_M * 1.5, 0.0])
    assert t.start_check(away, 0.0) == "wait" and t.placed_at is None, "not placed yet"
    assert t.start_check(plan.points, 1.0) == "wait" and t.placed_at == 1.0, "placed, nobody armed"
    assert [t.arm(k) for k in (0, 1, 1, 2)] == [True, True, False, True]
    assert t.start_check(plan.points, 2.0) == "start"
    t0 = t.start(10.0, np.zeros(2), B)
    assert t0 == pytest.approx(10.5) and t.phase == "moving"
    assert t.start_check(plan.points, 3.0) == "wait", "started once"
    x_d, v_d = t.reference(10.2)
    assert np.allclose(x_d, 0.0) and np.allclose(v_d, 0.0), "settling at the start point"
    x_d, v_d = t.reference(11.0)
    assert np.linalg.norm(v_d) == pytest.approx(0.01) and np.linalg.norm(x_d) == pytest.approx(0.005)
    assert not t.finished(12.4) and t.finished(12.5)
    t.observe_port(1, 11.0, -1e-4, 0.0, 0.05)
    assert t.observe_target(11.0, np.array([0.003, 0.002])) == pytest.approx(np.hypot(0.009, 0.007))
    summary = t.finish()
    assert t.phase == "done" and summary["min_observer_energy_j"] == -1e-4 and summary["peak_finger_force_n"] == 0.05
    assert t.observe_target(12.6, np.zeros(2)) is None and len(t.trace.t) == 1, "nothing counts after the end"


def test_controllers_that_never_arm_fail_the_task_naming_them() -> None:
    t = planned(arm_timeout_s=5.0)
    assert t.plan is not None
    t.arm(0)
    t.arm(2)
    assert t.start_check(t.plan.points, 100.0) == "wait"
    assert t.start_check(t.plan.points, 104.9) == "wait"
    assert t.start_check(t.plan.points, 105.1) == "timeout"
    assert t.missing() == [1] and t.waited_s(105.1) == pytest.approx(5.1)


def test_nothing_is_observed_before_the_motion_starts() -> None:
    t = planned()
    assert t.observe_target(0.1, np.zeros(2)) is None
    t.observe_port(0, 0.1, -1.0, 0.0, 9.0)
    t.observe_contacts(np.array([-1.0, 0.0, 0.0]))
    assert t.metrics is None and t.trace is None


def test_a_respawned_task_goes_on_with_the_same_plan_and_reference() -> None:
    t = planned(settle_s=0.3)
    assert t.plan is not None
    kept_before_motion = t.state()
    for k in range(3):
        t.arm(k)
    t.start(2.0, np.zeros(2), B)
    t.observe_target(2.5, np.array([0.001, 0.0]))
    t.observe_contacts(np.array([0.1, -0.02, 0.0]))
    kept = t.state()
    again = task()
    again.restore(kept)
    assert again.plan is not None and again.plan.indices == t.plan.indices and again.phase == "moving"
    assert np.allclose(again.reference(3.0)[0], t.reference(3.0)[0])
    assert again.metrics is not None and again.metrics.max_pull == pytest.approx(0.02) and len(again.trace.t) == 1
    early = task()
    early.restore(kept_before_motion)
    assert early.phase == "placing" and early.traj is None, "kept before the motion: places again, same plan"
    fresh = task()
    with pytest.raises(KeyError):
        fresh.restore({"traj.t0": 1.0})
    assert fresh.phase == "planning", "an unusable checkpoint changes nothing"


def test_bad_goals_are_refused() -> None:
    with pytest.raises(ConfigError, match="goal must be"):
        TargetTask({**resolve_table(PLANNER_PARAMS, {}, "target_planner"), "goal": [0.0, float("nan")]})
    with pytest.raises(PlanningError, match="outside the object"):
        task(goal=[0.2, 0.0]).make_plan(B, N, np.zeros(2))
