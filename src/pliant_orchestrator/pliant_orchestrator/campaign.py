"""``pliant campaign FILE.yaml``: one scenario over many conditions, with tables, plots and pass rates.

A campaign file names a scenario and what varies::

    name: target_pi_vs_passivity
    description: PI against passivity control over seeded goals
    scenario: target_point              # a shipped scenario's name, or a scenario file
    set:                                # fixed for every run, as --set takes them
      target_planner.task_duration_s: 6.0
    grid:                               # every combination of these is one condition
      finger_controller.target_control: [pi, passivity]
    draws:                              # seeded random values, drawn anew for each repeat
      target_planner.goal: {circle: {radius: [0.008, 0.02]}}
      magnetic_tracker.seed: {seed: 1000}        # 1000 + the repeat
    repeats: 8                          # runs per condition
    seed: 0                             # seeds the draws
    metrics: [target_error_final_m, path_deviation_max_m]   # summarised (default: the expectations')

Keys are ``NODE.PARAM`` as ``--set`` takes them (a node's label, or a name shared by several
nodes), or several joined by commas to give each the same value
(``needle_ekf.curvature,needle_controller.curvature``); a mapping value (a shape, a region
list) is passed as JSON. Draws:
``{uniform: [low, high]}``, ``{choice: [a, b, …]}``, ``{circle: {radius: R | [r_min, r_max],
centre: [x, y]}}`` (a point at a uniform angle), ``{box: {low: [...], high: [...]}}`` (a point
uniform in the box) and ``{seed: BASE}`` (BASE + the repeat). Repeat k's draws come from
``numpy.random.default_rng([seed, k])`` in the file's order: every condition sees the same
draws (paired comparisons), and the numbers do not depend on ``--jobs``.

Each run ("cell") goes in experiment mode in a process pool (``--jobs``, default: the cores), or,
with ``--graph``, as a graph run (``pliant run``, one at a time, each on a free domain id). A
cell that fails (its expectations unmet, or an error) is recorded with its reason and the
campaign goes on. Output, in ``campaigns/<timestamp>-<name>/`` (or ``--out``):

- ``results.csv``: one row per run — every varied value, each expectation's pass/fail, every
  metric (rows in cell order, so the same file and seeds give the same file);
- ``summary.md``: per condition, n, pass rate and median / p95 / max of the chosen metrics;
- ``plots/<metric>.png``: the metric per condition, box and points;
- ``cells/<n>/``: each run's own directory (``summary.json``, its trace; its figures with
  ``--figures``).

Ctrl-C stops cleanly: finished cells are kept and the tables written for them; ``--resume DIR``
runs only the cells not yet finished there.
"""

from __future__ import annotations

import contextlib
import csv
import io
import itertools
import json
import math
import multiprocessing
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field, replace
from datetime import datetime
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from pliant_orchestrator.errors import ScenarioError
from pliant_orchestrator.scenario import apply_overrides, load_scenario, parse_override, project_root

DRAW_KINDS = ("uniform", "choice", "circle", "box", "seed")
FILE_KEYS = ("name", "description", "scenario", "set", "grid", "draws", "repeats", "seed", "metrics")


@dataclass(frozen=True)
class Draw:
    key: str
    kind: str
    spec: Any

    def value(self, rng: np.random.Generator, repeat: int) -> Any:
        if self.kind == "uniform":
            return float(rng.uniform(self.spec[0], self.spec[1]))
        if self.kind == "choice":
            return self.spec[int(rng.integers(len(self.spec)))]
        if self.kind == "circle":
            r = self.spec["radius"]
            radius = float(rng.uniform(r[0], r[1]))
            angle = float(rng.uniform(0.0, 2.0 * math.pi))
            c = self.spec["centre"]
            return [c[0] + radius * math.cos(angle), c[1] + radius * math.sin(angle)]
        if self.kind == "box":
            return [float(v) for v in rng.uniform(self.spec["low"], self.spec["high"])]
        return int(self.spec) + repeat  # seed


@dataclass(frozen=True)
class Cell:
    index: int
    condition: tuple[tuple[str, Any], ...]  # the grid values
    repeat: int
    draws: tuple[tuple[str, Any], ...]

    @property
    def label(self) -> str:
        return condition_label(self.condition)

    def values(self) -> dict[str, Any]:
        return {**dict(self.condition), **dict(self.draws)}


@dataclass(frozen=True)
class Campaign:
    name: str
    scenario: str
    description: str = ""
    fixed: tuple[tuple[str, Any], ...] = ()
    grid: tuple[tuple[str, tuple[Any, ...]], ...] = ()
    draws: tuple[Draw, ...] = ()
    repeats: int = 1
    seed: int = 0
    metrics: tuple[str, ...] = ()
    path: Path | None = field(default=None, compare=False)

    def cells(self) -> list[Cell]:
        keys = [k for k, _ in self.grid]
        combos = list(itertools.product(*[v for _, v in self.grid])) if self.grid else [()]
        drawn = []
        for r in range(self.repeats):
            rng = np.random.default_rng([self.seed, r])
            drawn.append(tuple((d.key, d.value(rng, r)) for d in self.draws))
        out: list[Cell] = []
        for combo in combos:
            for r in range(self.repeats):
                out.append(Cell(len(out), tuple(zip(keys, combo, strict=True)), r, drawn[r]))
        return out


def condition_label(condition: Sequence[tuple[str, Any]]) -> str:
    return ", ".join(f"{k}={format_value(v)}" for k, v in condition) or "all"


def format_value(v: Any) -> str:
    """A value as one CSV / table field: floats in full (repr), lists and mappings as JSON."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return repr(v)
    if isinstance(v, (list, tuple, dict)):
        return json.dumps(v, separators=(",", ":"))
    return str(v)


def override_text(key: str, value: Any) -> str:
    """``NODE.PARAM=VALUE`` as --set takes it: JSON, which reads back as the same value. A
    mapping, an empty list or a list of lists / mappings (a shape, a region list: no ROS
    parameter type holds them) goes as its JSON text, which JSON-valued parameters take."""
    structured = isinstance(value, dict) or (isinstance(value, list) and (
        not value or any(isinstance(v, (dict, list)) for v in value)))
    return f"{key}={json.dumps(json.dumps(value) if structured else value)}"


# --------------------------------------------------------------------------- parsing
def _where(path: Path | None) -> str:
    return str(path) if path is not None else "campaign"


def _key(key: Any, at: str) -> str:
    """NODE.PARAM, or several joined by commas (the same value to each: a believed curvature
    that the filter and the controller share)."""
    if not isinstance(key, str):
        raise ScenarioError(f"{at}: keys must be NODE.PARAM strings, got {key!r}")
    for part in key.split(","):
        parse_override(f"{part.strip()}=0")  # the NODE.PARAM form, with --set's message
    return key


def key_parts(key: str) -> list[str]:
    return [part.strip() for part in key.split(",")]


def _numbers(value: Any, n: int | None, at: str) -> list[float]:
    if not isinstance(value, list) or (n is not None and len(value) != n) or not value or not all(
            isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in value):
        want = f"{n} finite numbers" if n is not None else "a list of finite numbers"
        raise ScenarioError(f"{at}: must be {want}, got {value!r}")
    return [float(v) for v in value]


def _draw(key: str, spec: Any, at: str) -> Draw:
    if not isinstance(spec, Mapping) or len(spec) != 1 or next(iter(spec)) not in DRAW_KINDS:
        raise ScenarioError(f"{at}: must be one of {{uniform: [low, high]}}, {{choice: [...]}}, {{circle: "
                            f"{{radius, centre}}}}, {{box: {{low, high}}}}, {{seed: BASE}}; got {spec!r}")
    kind, body = next(iter(spec.items()))
    at = f"{at}.{kind}"
    if kind == "uniform":
        low, high = _numbers(body, 2, at)
        if not low <= high:
            raise ScenarioError(f"{at}: low must not exceed high, got {body!r}")
        return Draw(key, kind, (low, high))
    if kind == "choice":
        if not isinstance(body, list) or not body:
            raise ScenarioError(f"{at}: must be a non-empty list of values, got {body!r}")
        return Draw(key, kind, tuple(body))
    if kind == "circle":
        if not isinstance(body, Mapping) or set(body) - {"radius", "centre"} or "radius" not in body:
            raise ScenarioError(f"{at}: must be {{radius: R | [r_min, r_max], centre: [x, y]}}, got {body!r}")
        r = body["radius"]
        radius = _numbers([r, r] if isinstance(r, (int, float)) and not isinstance(r, bool) else r, 2, f"{at}.radius")
        if not 0 <= radius[0] <= radius[1]:
            raise ScenarioError(f"{at}.radius: must be 0 <= r_min <= r_max, got {r!r}")
        centre = _numbers(body.get("centre", [0.0, 0.0]), 2, f"{at}.centre")
        return Draw(key, kind, {"radius": radius, "centre": centre})
    if kind == "box":
        if not isinstance(body, Mapping) or set(body) != {"low", "high"}:
            raise ScenarioError(f"{at}: must be {{low: [...], high: [...]}}, got {body!r}")
        lows, highs = _numbers(body["low"], None, f"{at}.low"), _numbers(body["high"], None, f"{at}.high")
        if len(lows) != len(highs) or any(a > b for a, b in zip(lows, highs, strict=True)):
            raise ScenarioError(f"{at}: low and high must have the same length and low <= high, got {dict(body)!r}")
        return Draw(key, kind, {"low": lows, "high": highs})
    if isinstance(body, bool) or not isinstance(body, int) or body < 0:
        raise ScenarioError(f"{at}: must be a non-negative integer (the first repeat's seed), got {body!r}")
    return Draw(key, kind, body)


def parse_campaign(data: Any, path: Path | None = None) -> Campaign:
    where = _where(path)
    if not isinstance(data, Mapping):
        raise ScenarioError(f"{where}: a campaign file is a mapping (name, scenario, grid, draws, …), got "
                            f"{type(data).__name__}")
    unknown = sorted(set(data) - set(FILE_KEYS))
    if unknown:
        raise ScenarioError(f"{where}: unknown key(s) {', '.join(map(str, unknown))}; allowed: {', '.join(FILE_KEYS)}")
    name = data.get("name") or (path.stem if path is not None else None)
    if not isinstance(name, str) or not name or "/" in name:
        raise ScenarioError(f"{where}: name must be a non-empty string without '/', got {name!r}")
    scenario = data.get("scenario")
    if not isinstance(scenario, str) or not scenario:
        raise ScenarioError(f"{where}: scenario must name a scenario (or a scenario file), got {scenario!r}")
    description = data.get("description", "")
    if not isinstance(description, str):
        raise ScenarioError(f"{where}: description must be a string, got {description!r}")
    sections: dict[str, Mapping[str, Any]] = {}
    for section in ("set", "grid", "draws"):
        raw = data.get(section) or {}
        if not isinstance(raw, Mapping):
            raise ScenarioError(f"{where}: {section} must be a mapping NODE.PARAM → value(s), got {raw!r}")
        sections[section] = raw
    fixed = tuple((_key(k, f"{where}: set"), v) for k, v in sections["set"].items())
    grid = []
    for k, values in sections["grid"].items():
        _key(k, f"{where}: grid")
        if not isinstance(values, list) or not values:
            raise ScenarioError(f"{where}: grid.{k}: must be a non-empty list of values, got {values!r}")
        grid.append((k, tuple(values)))
    draws = tuple(_draw(_key(k, f"{where}: draws"), v, f"{where}: draws.{k}") for k, v in sections["draws"].items())
    clash = {k for k, _ in grid} & {d.key for d in draws}
    if clash:
        raise ScenarioError(f"{where}: {', '.join(sorted(clash))} both in grid and in draws: choose one")
    repeats, seed = data.get("repeats", 1), data.get("seed", 0)
    for label, value, low in (("repeats", repeats, 1), ("seed", seed, 0)):
        if isinstance(value, bool) or not isinstance(value, int) or value < low:
            raise ScenarioError(f"{where}: {label} must be an integer >= {low}, got {value!r}")
    metrics = data.get("metrics") or []
    if not isinstance(metrics, list) or not all(isinstance(m, str) and m for m in metrics):
        raise ScenarioError(f"{where}: metrics must be a list of metric names, got {metrics!r}")
    campaign = Campaign(name=name, scenario=scenario, description=description, fixed=fixed, grid=tuple(grid),
                        draws=draws, repeats=repeats, seed=seed, metrics=tuple(metrics), path=path)
    runs = _conditions(campaign) * campaign.repeats  # counted, not built: the cells come once, when run
    if runs > 100_000:
        raise ScenarioError(f"{where}: {runs} runs: more than 100000, cut the grid or the repeats")
    return campaign


def campaign_path(name_or_path: str) -> Path:
    p = Path(name_or_path)
    if p.suffix in (".yaml", ".yml") or p.exists():
        return p
    return project_root() / "config" / "campaigns" / f"{name_or_path}.yaml"


def load_campaign(name_or_path: str) -> Campaign:
    path = campaign_path(name_or_path)
    if not path.is_file():
        shipped = sorted(q.stem for q in (project_root() / "config" / "campaigns").glob("*.yaml"))
        raise ScenarioError(f"no campaign file at {path} (shipped campaigns: {', '.join(shipped) or 'none'})")
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except yaml.YAMLError as exc:
        raise ScenarioError(f"{path}: not valid YAML: {exc}") from None
    campaign = parse_campaign(data, path)
    cell_scenario(campaign, campaign.cells()[0])  # the scenario and every key, checked before any run
    return campaign


def _scenario_ref(campaign: Campaign) -> str:
    """The scenario as named, or a path relative to the campaign file."""
    p = Path(campaign.scenario)
    if campaign.path is not None and p.suffix in (".yaml", ".yml") and not p.is_absolute():
        near = campaign.path.parent / p
        if near.exists():
            return str(near)
    return campaign.scenario


def cell_overrides(campaign: Campaign, cell: Cell) -> list[str]:
    return [override_text(part, v) for k, v in (*campaign.fixed, *cell.condition, *cell.draws)
            for part in key_parts(k)]


def cell_scenario(campaign: Campaign, cell: Cell) -> Any:
    from pliant_orchestrator.paramcheck import check_override_names, check_scenario

    texts = cell_overrides(campaign, cell)
    scenario = apply_overrides(load_scenario(_scenario_ref(campaign)), texts)
    check_override_names(scenario, [parse_override(t)[:2] for t in texts], "campaign key")
    check_scenario(scenario)
    return scenario


# --------------------------------------------------------------------------- running one cell
def _row(cell: Cell, summary: Mapping[str, Any] | None, error: str) -> dict[str, Any]:
    row: dict[str, Any] = {"cell": cell.index, "condition": cell.label, "repeat": cell.repeat, **cell.values()}
    ok = bool(summary and summary.get("ok")) and not error
    reason = error or ("" if summary is None or summary.get("ok") else str(summary.get("reason", "")))
    row.update({"ok": ok, "reason": reason})
    if summary is not None:
        for e in summary.get("expectations", []):
            row[f"expect:{e['metric']} {e['op']} {e['bound']:g}"] = bool(e["ok"])
        for k, v in sorted(summary.get("metrics", {}).items()):
            row[k] = v
        for k in summary.get("metrics_not_reached", []):
            row[k] = "not reached"
    return row


def run_cell_experiment(campaign: Campaign, cell: Cell, cell_dir: Path, figures: bool) -> dict[str, Any]:
    """One cell in experiment mode, in this process; its row (never raises for a bad cell)."""
    from pliant_orchestrator.experiment import run_experiment

    cell_dir.mkdir(parents=True, exist_ok=True)
    log = io.StringIO()
    try:
        scenario = cell_scenario(campaign, cell)
        _, summary = run_experiment(scenario, cell_dir, say=lambda line: print(line, file=log), report=figures)
        row = _row(cell, summary, "")
    except Exception as exc:  # a failing cell is recorded and the campaign goes on
        row = _row(cell, None, f"{type(exc).__name__}: {exc}")
    (cell_dir / "log.txt").write_text(log.getvalue(), encoding="utf-8")
    return row


def run_cell_graph(campaign: Campaign, cell: Cell, cell_dir: Path) -> dict[str, Any]:
    """One cell as a graph run (``pliant run`` in a child process, on a free domain id; a graph
    run always makes its own figures)."""
    cell_dir.mkdir(parents=True, exist_ok=True)
    try:
        cell_scenario(campaign, cell)
    except Exception as exc:
        return _row(cell, None, f"{type(exc).__name__}: {exc}")
    cmd = [sys.executable, "-m", "pliant_orchestrator.cli", "run", _scenario_ref(campaign), "--domain-id", "auto",
           "--run-dir", str(cell_dir), "--quiet"]
    for text in cell_overrides(campaign, cell):
        cmd += ["--set", text]
    with (cell_dir / "log.txt").open("w", encoding="utf-8") as log:
        code = subprocess.run(cmd, stdout=log, stderr=subprocess.STDOUT, check=False).returncode
    summary_file = cell_dir / "summary.json"
    if not summary_file.is_file():
        return _row(cell, None, f"pliant run exited {code} without a summary (see {cell_dir / 'log.txt'})")
    summary = json.loads(summary_file.read_text(encoding="utf-8"))
    return _row(cell, summary, "" if code in (0, 1) else f"pliant run exited {code}")


class _StopSignals:
    """SIGINT and SIGTERM end a campaign (tables written for the cells done), however it was
    started: like ``pliant run``, it takes both itself, so a campaign started from a script in
    the background (where SIGINT comes ignored) still stops on it. Main thread only."""

    def __init__(self) -> None:
        self.signum: int | None = None
        self.previous: dict[int, Any] = {}
        self._held = False  # in a step that must not be cut in two (a finished cell being recorded)
        self._pending = False
        if threading.current_thread() is threading.main_thread():
            self.previous = {s: signal.signal(s, self._on_signal) for s in (signal.SIGINT, signal.SIGTERM)}

    def _on_signal(self, signum: int, _frame: Any) -> None:
        if self.signum is None:
            self.signum = signum
            if self._held:
                self._pending = True
                return
            raise KeyboardInterrupt

    @contextlib.contextmanager
    def held(self) -> Iterator[None]:
        """A stop signal arriving inside waits for the end of the block: a finished cell is
        either recorded whole (its row.json and its row in the tables) or not at all."""
        self._held = True
        try:
            yield
        finally:
            self._held = False
            if self._pending:
                self._pending = False
                raise KeyboardInterrupt

    def restore(self) -> None:
        for s, handler in self.previous.items():
            signal.signal(s, handler)
        self.previous = {}


def _worker_init() -> None:
    """A pool worker leaves the campaign's process group, so that a signal to the group (a
    terminal's Ctrl-C, ``kill -TERM -PGID``) reaches the parent alone, which then ends the pool.
    A worker killed by it while idle died holding the pool's task-queue lock (an idle worker
    waits for its next task inside that lock), and ``Pool.terminate`` then waited for the lock
    for good: a SIGTERM to the group hung the campaign every time one worker was idle."""
    os.setpgid(0, 0)
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent handles Ctrl-C and ends the pool


def _pool_cell(args: tuple[Campaign, Cell, str, bool]) -> dict[str, Any]:
    campaign, cell, cell_dir, figures = args
    t0 = time.monotonic()
    row = run_cell_experiment(campaign, cell, Path(cell_dir), figures)
    return {**row, "_wall_s": time.monotonic() - t0}


# --------------------------------------------------------------------------- the campaign
def default_out_dir(campaign: Campaign) -> Path:
    return Path("campaigns") / f"{datetime.now().strftime('%Y%m%d-%H%M%S')}-{campaign.name}"


def finished_rows(out_dir: Path) -> dict[int, dict[str, Any]]:
    rows = {}
    for f in sorted((out_dir / "cells").glob("*/row.json")):
        try:
            row = json.loads(f.read_text(encoding="utf-8"))
            rows[int(row["cell"])] = row
        except (ValueError, KeyError, OSError):
            continue  # a cell cut off while writing: run again
    return rows


def _save_row(out_dir: Path, row: dict[str, Any]) -> None:
    d = out_dir / "cells" / str(row["cell"])
    d.mkdir(parents=True, exist_ok=True)
    tmp = d / "row.json.tmp"
    tmp.write_text(json.dumps({k: v for k, v in row.items() if not k.startswith("_")}, indent=1), encoding="utf-8")
    os.replace(tmp, d / "row.json")


class Progress:
    """One line per finished cell: done / total, failures, elapsed and the ETA."""

    def __init__(self, total: int, done: int, say: Callable[[str], None]) -> None:
        self.total, self.done, self.failed, self.say = total, done, 0, say
        self.t0, self.start_done = time.monotonic(), done

    def step(self, row: Mapping[str, Any]) -> None:
        self.done += 1
        self.failed += 0 if row["ok"] else 1
        elapsed = time.monotonic() - self.t0
        ran = self.done - self.start_done
        eta = elapsed / ran * (self.total - self.done) if ran else math.nan
        width = 24
        filled = int(width * self.done / max(self.total, 1))
        status = "ok" if row["ok"] else f"FAIL ({str(row['reason'])[:90]})"
        self.say(f"[{'#' * filled}{'.' * (width - filled)}] {self.done}/{self.total} cells, {self.failed} failed, "
                 f"{_hms(elapsed)} elapsed, ETA {_hms(eta)} — cell {row['cell']} {row['condition']} "
                 f"repeat {row['repeat']}: {status}")


def _hms(s: float) -> str:
    if not math.isfinite(s):
        return "?"
    s = round(s)
    return f"{s // 3600}:{s // 60 % 60:02d}:{s % 60:02d}" if s >= 3600 else f"{s // 60}:{s % 60:02d}"


def run_campaign(campaign: Campaign, out_dir: Path, *, jobs: int = 1, graph: bool = False, figures: bool = False,
                 say: Callable[[str], None] = print) -> tuple[int, dict[str, Any]]:
    """Run every cell not yet finished in ``out_dir`` and write the tables; (exit code, info).
    Exit 0 when every cell passed, 1 when some failed, 130 / 143 when ended by SIGINT / SIGTERM (tables written
    for the cells done)."""
    cells = campaign.cells()
    out_dir.mkdir(parents=True, exist_ok=True)
    _write_campaign_file(campaign, out_dir)
    done = finished_rows(out_dir)
    todo = [c for c in cells if c.index not in done]
    say(f"campaign {campaign.name}: {campaign.scenario}, {len(cells)} runs ({_conditions(campaign)} conditions × "
        f"{campaign.repeats} repeats), {'graph runs, one at a time' if graph else f'experiment mode, {jobs} jobs'}"
        f"; {len(done)} already done, in {out_dir}")
    progress = Progress(len(cells), len(done), say)
    interrupted: int | None = None  # the stop signal

    def finish(row: dict[str, Any]) -> None:
        with stop.held():
            _save_row(out_dir, row)
            done[int(row["cell"])] = row
            progress.step(row)

    def cell_dir(c: Cell) -> Path:
        return out_dir / "cells" / str(c.index)

    stop = _StopSignals()
    try:
        if graph or jobs <= 1 or len(todo) <= 1:
            for c in todo:
                finish(run_cell_graph(campaign, c, cell_dir(c)) if graph
                       else run_cell_experiment(campaign, c, cell_dir(c), figures))
        else:
            ctx = multiprocessing.get_context("spawn")
            with ctx.Pool(min(jobs, len(todo)), initializer=_worker_init) as pool:
                try:
                    for row in pool.imap_unordered(_pool_cell, [(campaign, c, str(cell_dir(c)), figures)
                                                                for c in todo]):
                        finish(row)
                except KeyboardInterrupt:
                    pool.terminate()
                    raise
    except KeyboardInterrupt:
        interrupted = stop.signum or signal.SIGINT
        say(f"interrupted ({signal.Signals(interrupted).name}): {len(done)} of {len(cells)} cells done; go on with "
            f"--resume {out_dir}")
    finally:
        stop.restore()
    rows = [done[c.index] for c in cells if c.index in done]
    write_results(out_dir, campaign, rows)
    metrics = list(campaign.metrics) or _expectation_metrics(rows)
    write_summary(out_dir, campaign, rows, metrics, len(cells))
    plots = write_plots(out_dir, rows, metrics)
    failed = sum(not r["ok"] for r in rows)
    say(f"campaign {campaign.name}: {len(rows)} of {len(cells)} runs, {len(rows) - failed} passed, {failed} failed; "
        f"{out_dir / 'results.csv'}, {out_dir / 'summary.md'}, {len(plots)} plots")
    code = 128 + interrupted if interrupted else (0 if failed == 0 else 1)
    return code, {"rows": rows, "cells": len(cells), "failed": failed, "out_dir": out_dir}


def _conditions(campaign: Campaign) -> int:
    return math.prod(len(v) for _, v in campaign.grid) if campaign.grid else 1


def _write_campaign_file(campaign: Campaign, out_dir: Path) -> None:
    """The campaign file kept beside its results (what --resume reads), its scenario made a
    path that holds from there when the file named one relative to itself."""
    copy = out_dir / "campaign.yaml"
    if campaign.path is None or not campaign.path.is_file() or campaign.path.resolve() == copy.resolve():
        return
    data = yaml.safe_load(campaign.path.read_text(encoding="utf-8"))
    ref = _scenario_ref(campaign)
    if ref != campaign.scenario:
        data["scenario"] = str(Path(ref).resolve())
    copy.write_text(yaml.safe_dump(data, sort_keys=False, allow_unicode=True), encoding="utf-8")


def _expectation_metrics(rows: Sequence[Mapping[str, Any]]) -> list[str]:
    out: list[str] = []
    for r in rows:
        for k in r:
            if k.startswith("expect:"):
                m = k[len("expect:"):].split(" ", 1)[0]
                if m not in out:
                    out.append(m)
    return out


def columns(campaign: Campaign, rows: Sequence[Mapping[str, Any]]) -> list[str]:
    """cell, condition, repeat, the varied values (the file's order), ok, reason, each
    expectation's pass/fail, then every metric (sorted)."""
    head = ["cell", "condition", "repeat", *[k for k, _ in campaign.grid], *[d.key for d in campaign.draws],
            "ok", "reason"]
    expects: list[str] = []
    metrics: set[str] = set()
    for r in rows:
        for k in r:
            if k.startswith("expect:") and k not in expects:
                expects.append(k)
            elif not k.startswith(("_", "expect:")) and k not in head:
                metrics.add(k)
    return head + expects + sorted(metrics)


def write_results(out_dir: Path, campaign: Campaign, rows: Sequence[Mapping[str, Any]]) -> Path:
    path = out_dir / "results.csv"
    cols = columns(campaign, rows)
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(cols)
    for r in rows:
        w.writerow(["" if r.get(c) is None else format_value(r[c]) for c in cols])
    path.write_text(buf.getvalue(), encoding="utf-8")
    return path


def _stats(values: Sequence[float]) -> str:
    if not values:
        return "—"
    a = np.asarray(values, dtype=float)
    return f"{_num(float(np.median(a)))} / {_num(float(np.percentile(a, 95)))} / {_num(float(a.max()))}"


def _num(v: float) -> str:
    return f"{v:.3g}"


def _by_condition(rows: Sequence[Mapping[str, Any]]) -> Iterator[tuple[str, list[Mapping[str, Any]]]]:
    order: dict[str, list[Mapping[str, Any]]] = {}
    for r in rows:
        order.setdefault(str(r["condition"]), []).append(r)
    yield from order.items()


def metric_values(rows: Sequence[Mapping[str, Any]], metric: str) -> list[float]:
    return [float(r[metric]) for r in rows if isinstance(r.get(metric), (int, float)) and not isinstance(
        r.get(metric), bool) and math.isfinite(float(r[metric]))]


def summary_table(rows: Sequence[Mapping[str, Any]], metrics: Sequence[str]) -> str:
    """The per-condition Markdown table (median / p95 / max per metric)."""
    lines = ["| condition | n | passed | " + " | ".join(f"{m} (median / p95 / max)" for m in metrics) + " |",
             "|---|---|---|" + "---|" * len(metrics)]
    for label, group in _by_condition(rows):
        passed = sum(bool(r["ok"]) for r in group)
        cells = []
        for m in metrics:
            vals = metric_values(group, m)
            missing = len(group) - len(vals)
            cells.append(_stats(vals) + (f" ({missing} not reached)" if missing else ""))
        lines.append(f"| {label} | {len(group)} | {passed} ({100.0 * passed / len(group):.0f} %) | "
                     + " | ".join(cells) + " |")
    return "\n".join(lines)


def write_summary(out_dir: Path, campaign: Campaign, rows: Sequence[Mapping[str, Any]], metrics: Sequence[str],
                  total: int) -> Path:
    failed = [r for r in rows if not r["ok"]]
    parts = [f"# Campaign {campaign.name}", ""]
    if campaign.description:
        parts += [campaign.description, ""]
    parts += [f"Scenario `{campaign.scenario}`, {len(rows)} of {total} runs done, "
              f"{len(rows) - len(failed)} passed its expectations. Repeats per condition: {campaign.repeats}, "
              f"draw seed {campaign.seed}.", ""]
    if campaign.fixed:
        parts += ["Fixed: " + ", ".join(f"`{k}={format_value(v)}`" for k, v in campaign.fixed), ""]
    if campaign.draws:
        parts += ["Drawn for each repeat: " + ", ".join(f"`{d.key}` ({d.kind} {format_value(d.spec)})"
                                                         for d in campaign.draws), ""]
    parts += [summary_table(rows, metrics), ""]
    if failed:
        parts += ["## Failed runs", ""]
        parts += [f"- cell {r['cell']} ({r['condition']}, repeat {r['repeat']}): {r['reason']}" for r in failed[:50]]
        if len(failed) > 50:
            parts.append(f"- … and {len(failed) - 50} more (results.csv)")
        parts.append("")
    path = out_dir / "summary.md"
    path.write_text("\n".join(parts), encoding="utf-8")
    return path


def write_plots(out_dir: Path, rows: Sequence[Mapping[str, Any]], metrics: Sequence[str]) -> list[Path]:
    """``plots/<metric>.png``: the metric per condition, a box and the runs as points."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out: list[Path] = []
    groups = list(_by_condition(rows))
    if not groups:
        return out
    (out_dir / "plots").mkdir(exist_ok=True)
    for m in metrics:
        data = [metric_values(g, m) for _, g in groups]
        if not any(data):
            continue
        fig, ax = plt.subplots(figsize=(max(4.0, 1.2 * len(groups) + 2), 3.6))
        ax.boxplot([d if d else [math.nan] for d in data], showfliers=False)
        rng = np.random.default_rng(0)
        for i, d in enumerate(data, start=1):
            ax.plot(i + rng.uniform(-0.12, 0.12, len(d)), d, "o", ms=3, alpha=0.6)
        ax.set_xticks(range(1, len(groups) + 1), [_wrap(label) for label, _ in groups], fontsize=7)
        ax.set_ylabel(m)
        ax.grid(alpha=0.3)
        fig.tight_layout()
        path = out_dir / "plots" / f"{m}.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        out.append(path)
    return out


def _wrap(label: str) -> str:
    return "\n".join(part.split(".", 1)[-1] for part in label.split(", "))


def check_jobs(jobs: int | None) -> int:
    if jobs is None:
        return max(1, os.cpu_count() or 1)
    if jobs < 1 or jobs > 256:
        raise ScenarioError(f"--jobs must be an integer in 1–256, got {jobs}")
    return jobs


def resume_campaign(out_dir: Path) -> Campaign:
    """The campaign a directory was made by (its copy of the campaign file)."""
    copy = out_dir / "campaign.yaml"
    if not copy.is_file():
        raise ScenarioError(f"--resume {out_dir}: no campaign.yaml there (not a campaign directory)")
    campaign = parse_campaign(yaml.safe_load(copy.read_text(encoding="utf-8")), copy)
    return replace(campaign, path=copy)
