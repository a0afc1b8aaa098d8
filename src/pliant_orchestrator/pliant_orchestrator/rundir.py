"""The run directory: its layout, what is written before a run starts and after it ends.

Layout: ``scenario.yaml`` (the scenario as run, overrides applied), ``params/<node>.yaml``
(each node's resolved parameters, in the ROS 2 parameter-file format), ``logs/<node>.log``
(each process's output), ``summary.json`` (written last), and the artefacts the nodes and
the report wrote (a bag, traces, figures, ``foxglove.json``).
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

import yaml

from pliant_orchestrator.scenario import Scenario, resolved_parameters

NOT_ARTEFACTS = ("logs", "params", "checkpoints")  # folders of the run's own bookkeeping


def default_run_dir(scenario: Scenario, base: Path | None = None) -> Path:
    stamp = time.strftime("%Y%m%d-%H%M%S")
    return (base or Path.cwd() / "runs") / f"{stamp}-{scenario.name}"


def prepare(run_dir: Path, scenario: Scenario) -> None:
    """Make the folders and write the scenario and every node's parameters, before any start."""
    (run_dir / "logs").mkdir(parents=True, exist_ok=True)
    (run_dir / "params").mkdir(exist_ok=True)
    (run_dir / "scenario.yaml").write_text(yaml.safe_dump(scenario.to_dict(), sort_keys=False), encoding="utf-8")
    for spec in scenario.nodes:
        (run_dir / "params" / f"{spec.label}.yaml").write_text(
            yaml.safe_dump({spec.fqn: {"ros__parameters": resolved_parameters(spec)}}, sort_keys=False),
            encoding="utf-8",
        )


def log_path(run_dir: Path, label: str) -> Path:
    return run_dir / "logs" / f"{label}.log"


def artefacts(run_dir: Path) -> list[str]:
    """The files the run produced (relative paths), its bookkeeping left out."""
    return sorted(
        str(f.relative_to(run_dir)) for f in run_dir.rglob("*")
        if f.is_file() and f.parts[len(run_dir.parts)] not in NOT_ARTEFACTS
        and f.name not in ("summary.json", "scenario.yaml")
    )


def write_summary(run_dir: Path, summary: dict[str, Any]) -> None:
    (run_dir / "summary.json").write_text(json.dumps(summary, indent=2) + "\n", encoding="utf-8")
