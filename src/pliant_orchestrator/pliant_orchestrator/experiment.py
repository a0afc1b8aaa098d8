"""``pliant experiment SCENARIO``: the scenario's core in one process, without DDS.

Reads the same scenario file and parameter files as ``pliant run``, resolves every node's
parameters the same way (files, then overrides), and runs each task group (a namespace with
a deformable_sim, a shape_planner and a finger_controller) deterministically — or the target task (a
deformable_sim, a target_planner and three target_finger_controllers).
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from scipy.stats import chi2

from pliant_core.deformable.config import SIM_PARAMS
from pliant_core.params import resolve_table
from pliant_core.shape.experiment import run_shape_experiment
from pliant_core.shape.task import CONTROLLER_PARAMS, PLANNER_PARAMS, planner_table
from pliant_core.target_point.experiment import run_target_experiment
from pliant_core.target_point.task import CONTROL_PARAMS as TARGET_CONTROL_PARAMS
from pliant_core.target_point.task import PLANNER_PARAMS as TARGET_PLANNER_PARAMS
from pliant_orchestrator.errors import ScenarioError
from pliant_orchestrator.expectations import judge, judge_runs
from pliant_orchestrator.scenario import NodeSpec, Scenario, resolved_parameters
from pliant_orchestrator.summary import format_summary
from pliant_orchestrator.tasks import ExperimentOptions, all_tasks, option_flag, refused_options, task_of


def _pick(params: dict[str, Any], table: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in params.items() if k in table}


def shape_groups(scenario: Scenario) -> list[tuple[NodeSpec, NodeSpec, list[NodeSpec]]]:
    """(simulator, planner, controllers) per task group: a namespace with a deformable_sim and
    a shape_planner, and the finger_controllers in it — or, when the scenario has one group,
    every finger_controller (e.g. one per finger, each in its own namespace)."""
    ns = lambda n: n.fqn.rsplit("/", 1)[0]
    sims = {ns(n): n for n in scenario.nodes if n.executable == "deformable_sim"}
    planners = {ns(n): n for n in scenario.nodes if n.executable == "shape_planner"}
    ctrls = [n for n in scenario.nodes if n.executable == "finger_controller"]
    spaces = sorted(set(sims) & set(planners))
    if not spaces or not ctrls:
        raise ScenarioError(f"scenario {scenario.name!r} has no shape-control group (a deformable_sim, a shape_planner"
                            " and finger_controllers): experiment mode cannot run it")
    groups = []
    for space in spaces:
        own = [c for c in ctrls if ns(c) == space] or (ctrls if len(spaces) == 1 else [])
        if not own:
            raise ScenarioError(f"scenario {scenario.name!r}: no finger_controller for the group {space or '/'}")
        groups.append((sims[space], planners[space], own))
    return groups


def run_experiment(scenario: Scenario, run_dir: Path, say: Callable[[str], None] = print, *,
                   seeds: int = 0, report: bool = True, command_delay_s: float = 0.0) -> tuple[int, dict[str, Any]]:
    """Run it, write summary.json (and the figures unless ``report`` is False); (exit code, summary)."""
    run_dir.mkdir(parents=True, exist_ok=True)
    (run_dir / "scenario.yaml").write_text(yaml.safe_dump(scenario.to_dict(), sort_keys=False), encoding="utf-8")
    started_at = datetime.now(UTC).astimezone()
    started = time.monotonic()
    ok, reason = True, "complete"
    if seeds < 0:
        raise ScenarioError(f"--seeds must be >= 0, got {seeds}")
    task = task_of(scenario)
    options = ExperimentOptions(seeds=seeds, command_delay_s=command_delay_s)
    for name in refused_options(task, options):
        flag = option_flag(name)
        owner = next((t for t in all_tasks() if name in t.options), None)
        raise ScenarioError(f"{flag} is for {owner.what if owner else 'no task'}; {scenario.name} is a {task.name} "
                            "scenario")
    if not (math.isfinite(command_delay_s) and 0.0 <= command_delay_s <= 1.0):
        raise ScenarioError(f"--command-delay must be between 0 and 1 s, got {command_delay_s!r}")
    per_run: list[dict[str, float]] = []
    metrics = task.run(scenario, run_dir, say, options, per_run)
    traces = task.traces(run_dir)
    artefacts = [str(p.relative_to(run_dir)) for p in task.report(run_dir)] if report else []
    finite = {k: v for k, v in sorted(metrics.items()) if isinstance(v, float) and math.isfinite(v)}
    # With --seeds every seeded run is held to the scenario's expectations.
    expectations, unmet = judge_runs(scenario.expect, per_run) if per_run else judge(scenario.expect, finite)
    if unmet:
        ok, reason = False, unmet
    summary = {
        "scenario": scenario.name, "mode": "experiment",
        "started_at": started_at.isoformat(timespec="seconds"), "ok": ok, "reason": reason, "exit_code": 0 if ok else 1,
        "wall_time_s": round(time.monotonic() - started, 3), "ready_after_s": 0.0, "nodes": {},
        "metrics": finite, "metrics_not_reached": sorted(k for k in metrics if k not in finite),
        "expectations": expectations,
        "artefacts": sorted(artefacts + traces),
    }
    (run_dir / "summary.json").write_text(json.dumps(summary, indent=2) + "\n", encoding="utf-8")
    for line in format_summary(summary, run_dir).splitlines():
        say(line)
    return (0 if ok else 1), summary


def _needle_node(scenario: Scenario, executable: str) -> dict[str, Any]:
    nodes = [n for n in scenario.nodes if n.executable == executable]
    if len(nodes) != 1:
        raise ScenarioError(f"scenario {scenario.name!r}: a needle task has one {executable} (got {len(nodes)})")
    return resolved_parameters(nodes[0])


def needle_parameters(scenario: Scenario) -> dict[str, dict[str, Any]]:
    """Each needle node's resolved parameters (executable → its task table's values)."""
    from pliant_core.needle import task as nt

    tables = {"needle_actuator": nt.ACTUATOR_PARAMS, "magnetic_tracker": nt.TRACKER_PARAMS,
              "needle_ekf": {**nt.EKF_PARAMS, **nt.SEQUENCER_PARAMS}, "needle_controller": nt.CONTROLLER_PARAMS,
              "needle_target": nt.TARGET_PARAMS}
    return {exe: _pick(_needle_node(scenario, exe), table) for exe, table in tables.items()}


def run_needle_task(scenario: Scenario, run_dir: Path, say: Callable[[str], None], seeds: int,
                    per_run: list[dict[str, float]]) -> dict[str, float]:
    """One insertion (the scenario's target), or ``seeds`` seeded feasible targets (each run's
    metrics appended to ``per_run``); each with the same inputs replayed open loop (the nominal
    plan without feedback) for comparison."""
    from pliant_core.needle import task as nt

    p = needle_parameters(scenario)

    def one(act: dict[str, Any], trk: dict[str, Any], ekf: dict[str, Any], ctl: dict[str, Any],
            tgt: dict[str, Any]) -> tuple[Any, Any]:
        res = nt.run_needle_experiment(act, trk, ekf, ctl, tgt)
        kappa_hat = resolve_table(nt.CONTROLLER_PARAMS, ctl, "needle_controller")["curvature"]
        plan = nt.run_needle_experiment({**act, "true_curvature": kappa_hat}, {**trk, "sigma": 0.0,
                                        "dropout_probability": 0.0}, ekf, ctl, tgt)
        blind = nt.run_needle_experiment(act, trk, ekf, ctl, tgt, feedback=False, replay=plan.inputs)
        return res, blind

    if not seeds:
        say(f"experiment {scenario.name}: target {p['needle_target'].get('target')} m")
        res, blind = one(p["needle_actuator"], p["magnetic_tracker"], p["needle_ekf"], p["needle_controller"],
                         p["needle_target"])
        res.trace.open_loop = np.asarray(blind.trace.true).reshape(-1, 3)
        res.trace.save(run_dir / "needle_trace.npz")
        say(f"  {res.stop}: {res.message}; true tip {res.metrics['tip_error_m'] * 1e3:.3f} mm from the target")
        return {**res.metrics, "tip_error_open_loop_m": blind.metrics["tip_error_m"]}
    kappa = resolve_table(nt.ACTUATOR_PARAMS, p["needle_actuator"], "needle_actuator")["true_curvature"]
    errors, blind_errors, nees_runs, rmse = [], [], [], []
    first = None
    for k in range(seeds):
        rng = np.random.default_rng(1000 + k)
        kappa_hat = kappa * (0.8 if k % 2 == 0 else 1.2)
        target = nt.feasible_target(rng, min(kappa, kappa_hat))
        ctl = {**p["needle_controller"], "curvature": kappa_hat}
        ekf = {**p["needle_ekf"], "curvature": kappa_hat}
        res, blind = one(p["needle_actuator"], {**p["magnetic_tracker"], "seed": 1000 + k}, ekf, ctl,
                         {**p["needle_target"], "target": target.tolist()})
        per_run.append({k: float(v) for k, v in res.metrics.items()})
        errors.append(res.metrics["tip_error_m"])
        blind_errors.append(blind.metrics["tip_error_m"])
        nees_runs.append(res.metrics["nees_mean"])
        rmse.append(res.metrics["ekf_position_rmse_m"])
        say(f"  seed {k:3d}: target {np.round(target * 1e3, 1).tolist()} mm, curvature believed {kappa_hat:g} 1/m: "
            f"{res.stop}, tip error {res.metrics['tip_error_m'] * 1e3:.3f} mm (open loop "
            f"{blind.metrics['tip_error_m'] * 1e3:.2f} mm), NEES {res.metrics['nees_mean']:.2f}")
        if first is None:
            first = res
            res.trace.open_loop = np.asarray(blind.trace.true).reshape(-1, 3)
            res.trace.save(run_dir / "needle_trace.npz")
    m = len(nees_runs)
    return {
        "tip_error_median_m": float(np.median(errors)), "tip_error_p95_m": float(np.percentile(errors, 95)),
        "tip_error_max_m": float(np.max(errors)), "tip_error_open_loop_median_m": float(np.median(blind_errors)),
        "nees_mean": float(np.mean(nees_runs)),
        "nees_band_low": float(chi2.ppf(0.025, 6 * m) / m), "nees_band_high": float(chi2.ppf(0.975, 6 * m) / m),
        "ekf_position_rmse_mean_m": float(np.mean(rmse)), "runs": float(m),
    }


def target_parameters(scenario: Scenario) -> tuple[dict[str, Any], dict[str, Any], list[dict[str, Any]]]:
    """(object, planner, the three finger controllers' parameters, by finger) of a target task:
    a deformable_sim, a target_planner and three target_finger_controllers."""
    sims = [n for n in scenario.nodes if n.executable == "deformable_sim"]
    planners = [n for n in scenario.nodes if n.executable == "target_planner"]
    ctrl_ps = [resolved_parameters(n) for n in scenario.nodes if n.executable == "target_finger_controller"]
    if len(sims) != 1 or len(planners) != 1 or len(ctrl_ps) != 3:
        raise ScenarioError(f"scenario {scenario.name!r}: a target task has one deformable_sim, one target_planner "
                            f"and three target_finger_controllers (got {len(sims)}, {len(planners)}, {len(ctrl_ps)})")
    by_finger = sorted(ctrl_ps, key=lambda p: int(p.get("finger", 0)))
    if sorted(int(p.get("finger", 0)) for p in by_finger) != [0, 1, 2]:
        raise ScenarioError(f"scenario {scenario.name!r}: the three target_finger_controllers must drive "
                            "fingers 0, 1, 2")
    sim_p = _pick(resolved_parameters(sims[0]), SIM_PARAMS)
    plan_p = _pick(resolved_parameters(planners[0]), TARGET_PLANNER_PARAMS)
    controls = [_pick(p, TARGET_CONTROL_PARAMS) for p in by_finger]
    return sim_p, plan_p, controls


def run_target_task(scenario: Scenario, run_dir: Path, say: Callable[[str], None]) -> dict[str, float]:
    """The target task: a deformable_sim, a target_planner and three target_finger_controllers."""
    sim_p, plan_p, controls = target_parameters(scenario)
    say(f"experiment {scenario.name}: target to {plan_p.get('goal', TARGET_PLANNER_PARAMS['goal'].default)} m, "
        f"{controls[0].get('target_control', 'pi')} control")

    def progress(t: float, err: float) -> None:
        say(f"  t={t:6.2f} s  target_error_m={err:.4g}")

    result = run_target_experiment(sim_p, plan_p, controls, progress=progress)
    result.trace.save(run_dir / "target_trace.npz")
    return dict(result.metrics)


def run_shape_task(scenario: Scenario, run_dir: Path, say: Callable[[str], None],
                   command_delay_s: float = 0.0) -> dict[str, float]:
    metrics: dict[str, float] = {}
    for sim_spec, plan_spec, ctrl_specs in shape_groups(scenario):
        sim_p = _pick(resolved_parameters(sim_spec), SIM_PARAMS)
        plan_all = resolved_parameters(plan_spec)
        plan_p = _pick(plan_all, planner_table(plan_all))
        ctrl_ps = [_pick(resolved_parameters(c), CONTROLLER_PARAMS) for c in ctrl_specs]
        ctrl_p = ctrl_ps[0]
        prefix = str(plan_all.get("metric_prefix", ""))
        label = prefix.rstrip(".") or "shape"
        say(f"experiment {scenario.name}/{label}: {plan_p.get('planner', PLANNER_PARAMS['planner'].default)} planner,"
            f" {ctrl_p.get('control_mode', CONTROLLER_PARAMS['control_mode'].default)} control"
            + (f", commands {command_delay_s * 1e3:g} ms late" if command_delay_s else ""))

        def progress(t: float, rms: float) -> None:
            say(f"  t={t:6.2f} s  rms_error_m={rms:.4g}")

        result = run_shape_experiment(sim_p, plan_p, ctrl_ps, label=label, progress=progress,
                                      command_delay_s=command_delay_s)
        name = f"shape_trace{'_' + label if prefix else ''}.npz"
        result.trace.save(run_dir / name)
        for k, v in result.metrics.items():
            metrics[f"{prefix}{k}"] = v
    return metrics
