"""A scenario's goals: bounds on its run metrics that decide whether a run is ``ok``.

A scenario file declares them under ``expect``, one metric a key, one or more comparisons
each::

    expect:
      rms_error_final_rel: {lt: 0.01}          # final RMS shape error below 1 % of the radius
      peak_finger_force_n: {le: 10.0}
      min_observer_energy_j: {ge: -1.0e-9}

The operators are ``lt`` (<), ``le`` (≤), ``gt`` (>), ``ge`` (≥) and ``eq`` (=). A run (graph or
experiment mode) holds every expectation against its final metrics; one that fails, or whose
metric the run never reported, makes the run fail (exit 1). Pure Python, no rclpy.
"""

from __future__ import annotations

import math
import operator
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from pliant_orchestrator.errors import ScenarioError

OPS: dict[str, tuple[str, Callable[[float, float], bool]]] = {
    "lt": ("<", operator.lt), "le": ("<=", operator.le), "gt": (">", operator.gt),
    "ge": (">=", operator.ge), "eq": ("==", operator.eq),
}


@dataclass(frozen=True)
class Expectation:
    metric: str
    op: str
    bound: float

    def judge(self, metrics: Mapping[str, float]) -> dict[str, Any]:
        """``{metric, op, bound, value, ok}``; ``value`` is None when the metric is missing."""
        value = metrics.get(self.metric)
        ok = value is not None and math.isfinite(value) and OPS[self.op][1](value, self.bound)
        return {"metric": self.metric, "op": self.op, "bound": self.bound,
                "value": None if value is None else float(value), "ok": bool(ok)}

    def __str__(self) -> str:
        return f"{self.metric} {OPS[self.op][0]} {self.bound:g}"


def parse_expectations(raw: Any, where: str) -> tuple[Expectation, ...]:
    """The ``expect`` mapping of a scenario file, validated (field named on any error)."""
    if raw is None:
        return ()
    if not isinstance(raw, Mapping):
        raise ScenarioError(f"{where}: expect must be a mapping metric → {{op: bound}}, got {raw!r}")
    out: list[Expectation] = []
    for metric, checks in raw.items():
        at = f"{where}: expect.{metric}"
        if not isinstance(metric, str) or not metric:
            raise ScenarioError(f"{where}: expect: metric names must be non-empty strings, got {metric!r}")
        if not isinstance(checks, Mapping) or not checks:
            raise ScenarioError(f"{at}: must be a mapping of one or more of {sorted(OPS)} to a number, "
                                f"got {checks!r}")
        for op, bound in checks.items():
            if op not in OPS:
                raise ScenarioError(f"{at}: unknown comparison {op!r}; allowed: {', '.join(OPS)}")
            if isinstance(bound, bool) or not isinstance(bound, (int, float)) or not math.isfinite(bound):
                raise ScenarioError(f"{at}.{op}: must be a finite number, got {bound!r}")
            out.append(Expectation(metric, op, float(bound)))
    return tuple(out)


def judge(expectations: tuple[Expectation, ...], metrics: Mapping[str, float]) -> tuple[list[dict[str, Any]], str]:
    """Each expectation judged, and the reason the run fails ("" when every one holds)."""
    results = [e.judge(metrics) for e in expectations]
    failed = []
    for e, r in zip(expectations, results, strict=True):
        if r["ok"]:
            continue
        failed.append(f"{e} (not reported)" if r["value"] is None else f"{e} (got {r['value']:.4g})")
    return results, ("expectation(s) not met: " + "; ".join(failed)) if failed else ""


def judge_runs(expectations: tuple[Expectation, ...],
               runs: Sequence[Mapping[str, float]]) -> tuple[list[dict[str, Any]], str]:
    """Every run held to each expectation (seeded repeats): ``value`` is the worst run's value,
    ``runs_passed`` how many of the runs met it; the reason names the failures."""
    results, failed = [], []
    for e in expectations:
        judged = [e.judge(m) for m in runs]
        passed = sum(r["ok"] for r in judged)
        values = [r["value"] for r in judged if r["value"] is not None]
        worst = None
        if values:
            worst = max(values) if e.op in ("lt", "le") else min(values) if e.op in ("gt", "ge") else \
                max(values, key=lambda v: abs(v - e.bound))
        results.append({"metric": e.metric, "op": e.op, "bound": e.bound, "value": worst,
                        "ok": bool(runs) and passed == len(runs), "runs_passed": passed, "runs": len(runs)})
        if not results[-1]["ok"]:
            failed.append(f"{e} (met in {passed} of {len(runs)} runs)")
    return results, ("expectation(s) not met: " + "; ".join(failed)) if failed else ""


def format_results(results: list[dict[str, Any]]) -> list[str]:
    """Console lines, one per expectation."""
    lines = []
    for r in results:
        value = "not reported" if r["value"] is None else f"{r['value']:.6g}"
        runs = f" (worst of {r['runs']} runs, {r['runs_passed']} met it)" if "runs" in r else ""
        lines.append(f"  {'ok  ' if r['ok'] else 'FAIL'} {r['metric']} {OPS[r['op']][0]} {r['bound']:g}: {value}{runs}")
    return lines
