"""What ``pliant fuzz`` plays into a scenario and how it judges the fuzzed run."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

from pliant_core.contract import load_contract
from pliant_orchestrator.fuzz import fuzz_targets, judge_fuzz, with_fuzzer
from pliant_orchestrator.scenario import ScenarioError, load_scenario


def test_needle_targets_are_the_topics_its_nodes_subscribe_to() -> None:
    targets = dict(fuzz_targets(load_scenario("needle_insertion"), load_contract()))
    assert targets == {"/clock": "clock", "/needle/command": "needle_command",
                       "/needle/joint_states": "needle_joint_states", "/needle/tip_truth": "needle_tip_truth",
                       "/tracker/pose": "tracker_pose", "/needle/estimate": "needle_estimate",
                       "/needle/ekf_state": "needle_ekf_state", "/needle/target": "needle_target"}


def test_targets_follow_namespaces_and_remappings() -> None:
    targets = fuzz_targets(load_scenario("target_point"), load_contract())
    names = [n for n, _ in targets]
    assert "/fingers/command" in names and "/target/desired" in names and "/object/target" in names
    assert "/finger_0/fingers/state" in names and "/fingers/state" in names, "relative names in each namespace"
    assert "/clock" in names, "the planner and the controllers run on sim time"
    assert not any(n.startswith("/pliant/") for n in names), "the run's own bus is not fuzzed"
    scenario = with_fuzzer(load_scenario("target_point"), targets, seed=3)
    fuzzer = scenario.nodes[-1]
    assert fuzzer.executable == "fuzzer" and not fuzzer.required and fuzzer.parameters["seed"] == 3
    assert fuzzer.parameters["topics"].split(",")[0] == f"{targets[0][0]}={targets[0][1]}"


def test_clock_is_fuzzed_only_where_a_node_runs_on_sim_time() -> None:
    names = [n for n, _ in fuzz_targets(load_scenario("deformable_sim"), load_contract())]
    assert "/clock" not in names and "/fingers/command" in names


def test_a_scenario_with_nothing_to_fuzz_is_refused() -> None:
    with pytest.raises(ScenarioError, match="nothing to fuzz"):
        with_fuzzer(load_scenario("needle_insertion"), [])


def _summary(**kw: Any) -> dict[str, Any]:
    base: dict[str, Any] = {"ok": True, "reason": "needle_monitor reported completion",
                            "nodes": {"a": {"exit_code": 0, "restarts": 0}, "b": {"exit_code": 0, "restarts": 0}},
                            "metrics": {"insertion_length_m": 0.080, "tip_error_m": 0.0003}}
    base.update(kw)
    return base


def _by_name(checks: list[Any]) -> dict[str, Any]:
    return {c.name: c for c in checks}


def test_a_clean_fuzzed_run_passes(tmp_path: Path) -> None:
    (tmp_path / "logs").mkdir()
    (tmp_path / "logs" / "a.log").write_text("[WARN] ignored needle/command: speed nan\n")
    checks = judge_fuzz(_summary(), tmp_path, _summary(metrics={"insertion_length_m": 0.0795}))
    assert all(c.ok for c in checks), checks
    assert "insertion_length_m 0.08 (clean 0.0795)" in _by_name(checks)["no motion caused"].detail


def test_each_failure_is_named(tmp_path: Path) -> None:
    (tmp_path / "logs").mkdir()
    (tmp_path / "logs" / "b.log").write_text("Traceback (most recent call last):\n  ValueError\n")
    fuzzed = _summary(ok=False, reason="timed out after 600 s wall time",
                      nodes={"a": {"exit_code": -11, "restarts": 0}, "b": {"exit_code": 0, "restarts": 1}},
                      metrics={"insertion_length_m": 0.124})
    c = _by_name(judge_fuzz(fuzzed, tmp_path, _summary()))
    assert not c["no node died"].ok and "a (exit -11" in c["no node died"].detail and "b (exit 0, restarts 1)" in \
        c["no node died"].detail
    assert not c["no traceback"].ok and "b.log" in c["no traceback"].detail
    assert not c["no motion caused"].ok and "insertion_length_m 0.124 > clean 0.08" in c["no motion caused"].detail
    assert not c["clear outcome"].ok


def test_a_failure_that_names_its_reason_is_a_clear_outcome(tmp_path: Path) -> None:
    fuzzed = _summary(ok=False, reason="expectation(s) not met: actuator_commands_refused == 0 (got 12)",
                      metrics={"insertion_length_m": 0.060})
    c = _by_name(judge_fuzz(fuzzed, tmp_path, None))
    assert c["clear outcome"].ok and "no motion caused" not in c, "less motion is no fault; no baseline: no check"
