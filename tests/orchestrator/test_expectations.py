"""A scenario's expectations decide a run's outcome: parsed strictly, judged on final metrics."""

from __future__ import annotations

from pathlib import Path

import pytest

from pliant_orchestrator.expectations import Expectation, format_results, judge, judge_runs, parse_expectations
from pliant_orchestrator.scenario import ScenarioError, available_scenarios, load_scenario, parse_scenario


def test_parse_and_judge_each_operator() -> None:
    exp = parse_expectations({"a": {"lt": 1.0}, "b": {"le": 2}, "c": {"gt": 0.0, "ge": 0.5}, "d": {"eq": 3}}, "s")
    assert [str(e) for e in exp] == ["a < 1", "b <= 2", "c > 0", "c >= 0.5", "d == 3"]
    results, reason = judge(exp, {"a": 0.99, "b": 2.0, "c": 0.5, "d": 3.0})
    assert [r["ok"] for r in results] == [True] * 5 and reason == ""
    results, reason = judge(exp, {"a": 1.0, "b": 2.0001, "c": 0.0, "d": 3.0})
    assert [r["ok"] for r in results] == [False, False, False, False, True]
    assert reason.startswith("expectation(s) not met: a < 1 (got 1)")
    assert "b <= 2 (got 2)" in reason and "c > 0 (got 0)" in reason


def test_a_missing_or_nan_metric_fails_its_expectation() -> None:
    exp = parse_expectations({"rms_error_final_rel": {"lt": 0.01}}, "s")
    results, reason = judge(exp, {})
    assert results == [{"metric": "rms_error_final_rel", "op": "lt", "bound": 0.01, "value": None, "ok": False}]
    assert "rms_error_final_rel < 0.01 (not reported)" in reason
    results, _ = judge(exp, {"rms_error_final_rel": float("nan")})
    assert not results[0]["ok"]
    assert "FAIL rms_error_final_rel < 0.01: not reported" in format_results(judge(exp, {})[0])[0]


@pytest.mark.parametrize(("raw", "message"), [
    ([1, 2], r"expect must be a mapping"),
    ({"m": 0.01}, r"expect.m: must be a mapping of one or more of"),
    ({"m": {}}, r"expect.m: must be a mapping of one or more of"),
    ({"m": {"below": 1}}, r"expect.m: unknown comparison 'below'; allowed: lt, le, gt, ge, eq"),
    ({"m": {"lt": "small"}}, r"expect.m.lt: must be a finite number, got 'small'"),
    ({"m": {"lt": float("nan")}}, r"expect.m.lt: must be a finite number"),
    ({"m": {"lt": True}}, r"expect.m.lt: must be a finite number, got True"),
])
def test_malformed_expectations_name_the_field(raw: object, message: str) -> None:
    with pytest.raises(ScenarioError, match=message):
        parse_expectations(raw, "s.yaml")
    with pytest.raises(ScenarioError, match=message):  # and so does the scenario that holds them
        parse_scenario({"nodes": [{"name": "p", "package": "pliant_nodes", "executable": "pliant_probe"}],
                        "end": {"duration_s": 1.0}, "expect": raw})


def test_seeded_runs_are_each_held_to_the_expectations() -> None:
    exp = (Expectation("tip_error_m", "lt", 1e-3), Expectation("reached", "eq", 1.0))
    results, reason = judge_runs(exp, [{"tip_error_m": 2e-4, "reached": 1.0}, {"tip_error_m": 1.5e-3, "reached": 1.0},
                                       {"tip_error_m": 5e-4, "reached": 0.0}])
    assert results[0]["value"] == 1.5e-3 and results[0]["runs_passed"] == 2 and not results[0]["ok"]
    assert results[1]["value"] == 0.0 and results[1]["runs_passed"] == 2
    assert reason == ("expectation(s) not met: tip_error_m < 0.001 (met in 2 of 3 runs); "
                      "reached == 1 (met in 2 of 3 runs)")
    assert judge_runs(exp, [{"tip_error_m": 2e-4, "reached": 1.0}])[1] == ""


def test_every_shipped_task_scenario_declares_its_goals() -> None:
    for name in available_scenarios():
        sc = load_scenario(name)
        assert sc.expect, f"{name} declares no expectations"
        # Written back in the resolved scenario of the run directory, parseable again.
        again = parse_expectations(sc.to_dict()["expect"], name)
        assert again == sc.expect


def test_the_console_summary_says_which_metrics_were_not_reached(tmp_path: Path) -> None:
    """A settling time the run never reached used to vanish from the console."""
    from pliant_orchestrator.summary import format_summary

    summary = {"scenario": "s", "ok": False, "reason": "r", "wall_time_s": 1.0, "ready_after_s": 0.1, "nodes": {},
               "metrics": {"rms_error_final_m": 1e-3}, "metrics_not_reached": ["time_to_1pct_of_initial_s"],
               "expectations": [], "artefacts": []}
    text = format_summary(summary, tmp_path)
    assert "rms_error_final_m" in text
    assert any(line.split() == ["time_to_1pct_of_initial_s", "not", "reached"] for line in text.splitlines()), text
