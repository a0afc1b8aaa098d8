"""``pliant fuzz``: bad variants of genuine messages on every topic the needle graph's nodes
subscribe to kill nothing, raise no traceback, move the needle no further than a clean run,
and the run still ends with a clear outcome."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from pliant_core.contract import load_contract
from pliant_orchestrator.fuzz import fuzz_targets
from pliant_orchestrator.scenario import load_scenario
from pliant_orchestrator.testing import run_cli

pytestmark = [pytest.mark.graph, pytest.mark.slow]


def test_fuzzed_needle_run_kills_nothing_and_moves_nothing(tmp_path: Path, ros_domain: int) -> None:
    code, _, out = run_cli("fuzz", "needle_insertion", "--baseline", "experiment", "--seed", "1", "--domain-id",
                           str(ros_domain), "--run-dir", str(tmp_path), "--quiet", "--end-timeout", "240")
    report = json.loads((tmp_path / "fuzz_report.json").read_text())
    assert code == 0, out[-4000:]
    assert report["ok"] and [c["name"] for c in report["checks"]] == [
        "no node died", "no traceback", "no motion caused", "clear outcome"]
    targets = [n for n, _ in fuzz_targets(load_scenario("needle_insertion"), load_contract())]
    assert sorted(report["sent_per_topic"]) == sorted(targets), "every input topic got its bad messages"
    assert all(n >= 5 for n in report["sent_per_topic"].values()), report["sent_per_topic"]  # /clock: its 5 times
    assert report["metrics"]["fuzz_variants_sent"] == sum(report["sent_per_topic"].values())
    # The stage moved only on the controller's commands: a stranger on needle/command was refused.
    assert report["metrics"]["actuator_commands_refused_foreign"] >= 1
    assert report["metrics"]["insertion_length_m"] <= report["clean_metrics"]["insertion_length_m"] + 0.002
