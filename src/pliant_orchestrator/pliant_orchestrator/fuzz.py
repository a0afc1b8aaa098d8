"""``pliant fuzz SCENARIO``: a clean run, then the same run with bad messages played into it.

The fuzzed run adds a ``pliant_fuzzer`` node (:mod:`pliant_nodes.fuzzer`) that sends bad
variants of genuine messages (:mod:`pliant_core.fuzz`) on every contract topic a node of the
scenario subscribes to, one topic after another. The fuzzed run passes when

- **no node died**: every process ended with exit code 0 and none was restarted;
- **no traceback** is in any node's log;
- **no motion was caused**: each motion metric (``MOTION_METRICS``: finger travel and force,
  needle insertion) is no larger than the clean run's by more than its tolerance;
- **the outcome is clear**: the run met its expectations, or failed naming why — not by
  timing out (a hang) and not by a node's exit.

Without a clean run (``--no-baseline``) the motion check is left out; ``--baseline DIR``
takes the clean run from an earlier run directory, ``--baseline experiment`` from the same
scenario in experiment mode (deterministic, about a second). The verdict goes to the console and to
``<run dir>/fuzz_report.json``; the exit status is 0 when every check passed, else 1.
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from pliant_core.contract import ANY_NODE, Contract
from pliant_orchestrator.errors import ScenarioError
from pliant_orchestrator.scenario import NodeSpec, Scenario

# metric → (relative, absolute) tolerance on how much more of it a fuzzed run may show
MOTION_METRICS: dict[str, tuple[float, float]] = {
    "finger_travel_m": (0.10, 0.005),
    "peak_finger_force_n": (0.10, 0.5),
    "max_pull_force_n": (0.0, 0.01),
    "insertion_length_m": (0.02, 0.002),
}
# The run's own bus (metrics, completion) is the orchestrator's, not an input of the method.
NOT_FUZZED = ("run_metrics", "run_status")


def _resolve(spec: NodeSpec, name: str) -> str:
    """``name`` as ``spec``'s node sees it: through its remappings, in its namespace."""
    name = str(spec.remappings.get(name, name))
    if name.startswith("/"):
        return name
    ns = spec.fqn.rsplit("/", 1)[0]
    return f"{ns}/{name}"


def _sim_time(spec: NodeSpec) -> bool:
    from pliant_orchestrator.scenario import resolved_parameters

    return bool(resolved_parameters(spec).get("use_sim_time", False))


def fuzz_targets(scenario: Scenario, contract: Contract) -> list[tuple[str, str]]:
    """(resolved topic name, contract id) of every contract topic a node of ``scenario``
    subscribes to (``/clock`` only where a node runs on sim time), in contract order."""
    out: list[tuple[str, str]] = []
    for t in contract.topics.values():
        if t.id in NOT_FUZZED:
            continue
        for spec in scenario.nodes:
            if spec.package == "pliant_bag" or spec.executable == "fuzzer":
                continue
            listed = t.subscribers
            subscribes = set(spec.contract_names) & set(listed) or (ANY_NODE in listed and _sim_time(spec))
            if subscribes:
                name = _resolve(spec, t.name)
                if (name, t.id) not in out:
                    out.append((name, t.id))
    return out


def with_fuzzer(scenario: Scenario, targets: list[tuple[str, str]], **params: Any) -> Scenario:
    """The scenario plus a ``pliant_fuzzer`` node (not required: it is the tester) for ``targets``."""
    if not targets:
        raise ScenarioError(f"scenario {scenario.name!r}: none of its nodes subscribes to a contract topic "
                            "(nothing to fuzz)")
    spec = NodeSpec(name="pliant_fuzzer", package="pliant_nodes", executable="fuzzer", required=False,
                    parameters={"topics": ",".join(f"{n}={i}" for n, i in targets), **params})
    return dataclasses.replace(scenario, nodes=(*scenario.nodes, spec))


@dataclasses.dataclass(frozen=True)
class Check:
    name: str
    ok: bool
    detail: str


def _tracebacks(run_dir: Path) -> list[str]:
    out = []
    for log in sorted((run_dir / "logs").glob("*.log")):
        text = log.read_text(encoding="utf-8", errors="replace")
        if "Traceback (most recent call last)" in text:
            out.append(log.name)
    return out


def judge_fuzz(fuzzed: Mapping[str, Any], run_dir: Path, clean: Mapping[str, Any] | None) -> list[Check]:
    """The checks of a fuzzed run's ``summary.json`` (and logs), against a clean run's summary."""
    checks: list[Check] = []
    died = [f"{name} (exit {n['exit_code']}, restarts {n['restarts']})" for name, n in fuzzed.get("nodes", {}).items()
            if n.get("exit_code") not in (0, None) or n.get("restarts", 0)]
    checks.append(Check("no node died", not died, ", ".join(died) or "every process ended with exit code 0"))
    tb = _tracebacks(run_dir)
    checks.append(Check("no traceback", not tb, f"in {', '.join(tb)}" if tb else "none in any node log"))
    if clean is not None:
        more = []
        compared = []
        fm, cm = fuzzed.get("metrics", {}), clean.get("metrics", {})
        for metric, (rel, absolute) in MOTION_METRICS.items():
            if metric not in fm or metric not in cm:
                continue
            f, c = float(fm[metric]), float(cm[metric])
            compared.append(f"{metric} {f:.4g} (clean {c:.4g})")
            if not math.isfinite(f) or f > c + max(rel * abs(c), absolute):
                more.append(f"{metric} {f:.4g} > clean {c:.4g} + tolerance")
        checks.append(Check("no motion caused", not more,
                            "; ".join(more) or ("; ".join(compared) if compared else "no motion metric to compare")))
    reason = str(fuzzed.get("reason", ""))
    clear = bool(fuzzed.get("ok")) or (bool(reason) and "timed out" not in reason and "exit code" not in reason)
    checks.append(Check("clear outcome", clear, ("OK: " if fuzzed.get("ok") else "FAILED: ") + reason))
    return checks


def fuzz_scenario(scenario: Scenario, run_dir: Path, run: Callable[[Scenario, Path], Any], *,
                  say: Callable[[str], None], baseline: Path | str | None = None, clean_run: bool = True,
                  params: Mapping[str, Any] | None = None,
                  topics: list[str] | None = None) -> tuple[int, list[Check]]:
    """Run ``scenario`` clean (unless ``baseline`` names an earlier run directory, or is
    ``"experiment"``: the same scenario in experiment mode, about a second; or ``clean_run``
    is False), then fuzzed; ``run(scenario, dir)`` runs one and returns its
    RunResult. Returns the exit status (0 = every check passed) and the checks."""
    from pliant_core.contract import load_contract

    targets = fuzz_targets(scenario, load_contract())
    if topics is not None:
        unknown = sorted(set(topics) - {n for n, _ in targets})
        if unknown:
            raise ScenarioError(f"--topics: {', '.join(unknown)} is no input topic of {scenario.name!r}; its inputs: "
                                f"{', '.join(n for n, _ in targets)}")
        targets = [(n, i) for n, i in targets if n in topics]
    fuzzed_scenario = with_fuzzer(scenario, targets, **dict(params or {}))
    say(f"fuzz {scenario.name}: {len(targets)} topics: {', '.join(n for n, _ in targets)}")
    clean: Mapping[str, Any] | None = None
    if baseline == "experiment":
        from pliant_orchestrator.experiment import run_experiment

        _, clean = run_experiment(scenario, run_dir / "clean-experiment", say=lambda _line: None)
        say(f"clean run: experiment mode ({'OK' if clean.get('ok') else 'FAILED'})")
    elif baseline is not None:
        baseline = Path(baseline)
        try:
            clean = json.loads((baseline / "summary.json").read_text(encoding="utf-8"))
        except (OSError, ValueError) as exc:
            raise ScenarioError(f"--baseline {baseline}: no readable summary.json ({exc})") from None
        say(f"clean run: {baseline} ({'OK' if clean.get('ok') else 'FAILED'})")
    elif clean_run:
        say("clean run first (the motion it causes is the reference)")
        clean = run(scenario, run_dir / "clean").summary
    say("fuzzed run")
    result = run(fuzzed_scenario, run_dir / "fuzzed")
    checks = judge_fuzz(result.summary, run_dir / "fuzzed", clean)
    sent = {}
    try:
        sent = json.loads((run_dir / "fuzzed" / "fuzz_sent.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        checks.append(Check("fuzzer finished", False, "no fuzz_sent.json: the fuzzer did not get through its topics "
                            "before the run ended"))
    per_topic: dict[str, int] = {}
    for s in sent.get("sent", []):
        per_topic[s["topic"]] = per_topic.get(s["topic"], 0) + 1
    report = {"scenario": scenario.name, "ok": all(c.ok for c in checks),
              "checks": [dataclasses.asdict(c) for c in checks], "sent_per_topic": per_topic,
              "unmatched_topics": sent.get("unmatched", []), "skipped_topics": sent.get("skipped", []),
              "metrics": result.summary.get("metrics", {}),
              "clean_metrics": dict(clean.get("metrics", {})) if clean else None}
    run_dir.mkdir(parents=True, exist_ok=True)
    (run_dir / "fuzz_report.json").write_text(json.dumps(report, indent=2), encoding="utf-8")
    say(f"bad messages sent: {sum(per_topic.values())} on {len(per_topic)} topics"
        + (f"; skipped (no subscriber in the running graph): {', '.join(sent['skipped'])}" if sent.get("skipped")
           else ""))
    for c in checks:
        say(f"  {'ok  ' if c.ok else 'FAIL'} {c.name}: {c.detail}")
    say(f"fuzz {scenario.name}: {'PASSED' if report['ok'] else 'FAILED'} → {run_dir / 'fuzz_report.json'}")
    return (0 if report["ok"] else 1), checks
