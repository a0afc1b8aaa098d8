"""Campaigns: the file checked field by field, seeded draws shared across conditions, the same
results whatever --jobs, failing cells recorded, --resume and Ctrl-C (experiment mode)."""

from __future__ import annotations

import contextlib
import csv
import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from pliant_orchestrator.campaign import load_campaign, parse_campaign, run_campaign
from pliant_orchestrator.errors import ScenarioError
from pliant_orchestrator.scenario import parse_override


def small(**extra: Any) -> dict[str, Any]:
    """Target point, 1 s of task: about a second a run."""
    data: dict[str, Any] = {
        "name": "small", "scenario": "target_point",
        "set": {"target_planner.task_duration_s": 1.0},
        "grid": {"finger_controller.target_control": ["pi", "passivity"]},
        "draws": {"target_planner.goal": {"circle": {"radius": [0.008, 0.012]}}},
        "repeats": 2, "metrics": ["target_error_final_m", "path_deviation_max_m"],
    }
    data.update(extra)
    return data


def write(tmp_path: Path, data: dict[str, Any]) -> Path:
    path = tmp_path / "c.yaml"
    path.write_text(yaml.safe_dump(data), encoding="utf-8")
    return path


@pytest.mark.parametrize("change, message", [
    ({"grids": {}}, "unknown key"),
    ({"scenario": ""}, "scenario must name"),
    ({"grid": {"finger_controller.target_control": []}}, "grid.finger_controller.target_control: must be a "
     "non-empty list"),
    ({"grid": {"kp": [1]}}, r"expected node\.param=value"),
    ({"draws": {"target_planner.goal": {"gauss": [0, 1]}}}, "draws.target_planner.goal: must be one of"),
    ({"draws": {"target_planner.goal": {"uniform": [1.0, 0.0]}}}, "low must not exceed high"),
    ({"draws": {"target_planner.goal": {"circle": {"radius": [0.02, 0.01]}}}}, "r_min <= r_max"),
    ({"draws": {"target_planner.goal": {"box": {"low": [0, 0], "high": [1]}}}}, "same length"),
    ({"draws": {"finger_controller.target_control": {"choice": ["pi"]}}}, "both in grid and in draws"),
    ({"repeats": 0}, "repeats must be an integer >= 1"),
    ({"metrics": "x"}, "metrics must be a list"),
])
def test_a_malformed_campaign_names_the_field(change: dict[str, Any], message: str) -> None:
    with pytest.raises(ScenarioError, match=message):
        parse_campaign(small(**change))


def test_an_unknown_parameter_is_refused_before_any_run(tmp_path: Path) -> None:
    with pytest.raises(ScenarioError, match="target_gain"):
        load_campaign(str(write(tmp_path, small(grid={"finger_controller.target_gain": [1.0]}))))
    with pytest.raises(ScenarioError, match="no campaign file"):
        load_campaign(str(tmp_path / "none.yaml"))


def test_draws_are_seeded_shared_across_conditions_and_in_range() -> None:
    c = parse_campaign(small(repeats=5, draws={
        "target_planner.goal": {"circle": {"radius": [0.008, 0.012], "centre": [0.001, 0.0]}},
        "deformable_sim.stiffness": {"uniform": [40.0, 60.0]},
        "magnetic_tracker.seed": {"seed": 1000}}))
    cells = c.cells()
    assert len(cells) == 10 and [x.index for x in cells] == list(range(10))
    pi, passivity = cells[:5], cells[5:]
    assert [x.draws for x in pi] == [x.draws for x in passivity], "paired: the same draws in every condition"
    assert len({repr(x.draws) for x in pi}) == 5, "each repeat draws anew"
    for x in pi:
        d = dict(x.draws)
        r = math.dist(d["target_planner.goal"], [0.001, 0.0])
        assert 0.008 <= r <= 0.012 and 40.0 <= d["deformable_sim.stiffness"] <= 60.0
        assert d["magnetic_tracker.seed"] == 1000 + x.repeat
    again = parse_campaign(small(repeats=5)).cells()[3].draws
    assert again == parse_campaign(small(repeats=5)).cells()[3].draws, "the same seed, the same draws"
    assert parse_campaign(small(repeats=5, seed=1)).cells()[3].draws != again


def test_a_mapping_value_reaches_the_node_as_json() -> None:
    from pliant_orchestrator.campaign import override_text

    text = override_text("shape_planner.desired_shape", {"kind": "circle", "radius": 0.05})
    assert parse_override(text)[2] == '{"kind": "circle", "radius": 0.05}'
    assert parse_override(override_text("target_planner.goal", [0.01, 0.002]))[2] == [0.01, 0.002]
    assert parse_override(override_text("finger_controller.target_control", "pi"))[2] == "pi"
    assert parse_override(override_text("deformable_sim.regions", []))[2] == "[]", "an empty region list: JSON"


def test_a_key_joining_several_parameters_gives_each_the_value() -> None:
    from pliant_orchestrator.campaign import cell_overrides

    c = parse_campaign({"name": "n", "scenario": "needle_insertion",
                        "grid": {"needle_ekf.curvature,needle_controller.curvature": [8.0, 12.0]}})
    assert cell_overrides(c, c.cells()[1]) == ["needle_ekf.curvature=12.0", "needle_controller.curvature=12.0"]
    with pytest.raises(ScenarioError, match=r"expected node\.param=value"):
        parse_campaign({"name": "n", "scenario": "x", "grid": {"needle_ekf.curvature,curvature": [8.0]}})


def test_the_shipped_campaigns_load() -> None:
    from pliant_orchestrator.scenario import project_root

    files = sorted((project_root() / "config" / "campaigns").glob("*.yaml"))
    assert len(files) >= 4
    for f in files:
        c = load_campaign(str(f))  # every key checked against its node's table
        assert c.cells() and c.metrics, f.name


def rows(path: Path) -> list[dict[str, str]]:
    with path.open(encoding="utf-8") as f:
        return list(csv.DictReader(f))


def test_the_same_results_whatever_the_jobs_with_a_failing_cell_recorded(tmp_path: Path) -> None:
    # target_kp -1 is out of its range: that condition's cells fail with the reason, the rest run.
    data = small(grid={"finger_controller.target_control": ["pi", "passivity"],
                       "finger_controller.target_kp": [25.0, -1.0]}, repeats=1)
    campaign = parse_campaign(data, write(tmp_path, data))
    lines: list[str] = []
    code1, info1 = run_campaign(campaign, tmp_path / "one", jobs=1, say=lines.append)
    code2, _ = run_campaign(campaign, tmp_path / "two", jobs=2, say=lambda _: None)
    assert code1 == code2 == 1, "some cells failed"
    one, two = (tmp_path / d / "results.csv" for d in ("one", "two"))
    assert one.read_bytes() == two.read_bytes(), "the same numbers, whatever --jobs"
    table = rows(one)
    assert [r["cell"] for r in table] == ["0", "1", "2", "3"]
    bad = [r for r in table if r["finger_controller.target_kp"] == "-1.0"]
    assert len(bad) == 2 and all(r["ok"] == "false" and "target_kp" in r["reason"] for r in bad)
    good = [r for r in table if r["finger_controller.target_kp"] == "25.0"]
    assert all(float(r["target_error_final_m"]) < 0.02 for r in good), good
    assert all("expect:target_error_final_m lt 0.0005" in r for r in table)
    summary = (tmp_path / "one" / "summary.md").read_text(encoding="utf-8")
    assert "| finger_controller.target_control=pi, finger_controller.target_kp=25.0 | 1 |" in summary
    assert "## Failed runs" in summary and "target_kp" in summary
    assert (tmp_path / "one" / "plots" / "target_error_final_m.png").stat().st_size > 1000
    failed = sum(r["ok"] == "false" for r in table)  # 1 s of task: the error goal may be unmet too
    assert any(f"4/4 cells, {failed} failed" in line and "ETA" in line for line in lines), lines
    assert info1["failed"] == failed >= 2


def test_resume_runs_only_the_unfinished_cells(tmp_path: Path) -> None:
    from pliant_orchestrator.campaign import resume_campaign

    data = small(repeats=2, grid={"finger_controller.target_control": ["pi"]})
    out = tmp_path / "out"
    code1, _ = run_campaign(parse_campaign(data, write(tmp_path, data)), out, say=lambda _: None)
    first = (out / "results.csv").read_bytes()
    (out / "cells" / "1" / "row.json").unlink()
    lines: list[str] = []
    code, _ = run_campaign(resume_campaign(out), out, say=lines.append)
    assert code == code1 and "1 already done" in lines[0], lines[0]
    assert sum("cells," in line for line in lines) == 1, "one cell ran again"
    assert (out / "results.csv").read_bytes() == first
    with pytest.raises(ScenarioError, match="not a campaign directory"):
        resume_campaign(tmp_path)
    from pliant_orchestrator.cli import main

    assert main(["campaign", str(tmp_path / "c.yaml"), "--out", str(out)]) == 2, "no silent reuse of old runs"


def children_of(pid: int) -> list[int]:
    """The processes whose parent is ``pid`` (from /proc)."""
    out = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                stat = (d / "stat").read_text()
            except OSError:  # gone meanwhile
                continue
            if int(stat.rsplit(")", 1)[1].split()[1]) == pid:
                out.append(int(d.name))
    return out


def running(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return True


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
@pytest.mark.parametrize("controls, repeats, after", [(["pi", "passivity"], 6, 1), (["pi"], 3, 2)],
                         ids=["workers-busy", "one-worker-idle"])
def test_ctrl_c_stops_cleanly_and_keeps_the_finished_cells(tmp_path: Path, signum: int, controls: list[str],
                                                           repeats: int, after: int) -> None:
    """SIGINT (a terminal's Ctrl-C, to the whole group) or SIGTERM: exit 128 + the signal, the
    finished cells kept. The campaign takes both itself, so this holds also where the test
    runs with SIGINT ignored (a pytest started in the background of a script, `cmd &`).

    With 3 cells on 2 workers, after the second finished cell one worker is idle, waiting for a
    task inside the pool's queue lock: a SIGTERM to the group that killed it there hung the
    campaign in ``Pool.terminate`` every time (a loaded suite hit it with 12 cells). The workers
    now leave the group; the campaign ends them."""
    data = small(repeats=repeats, grid={"finger_controller.target_control": controls})
    total = len(controls) * repeats
    path = write(tmp_path, data)
    out = tmp_path / "out"
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen([sys.executable, "-m", "pliant_orchestrator.cli", "campaign", str(path), "--jobs", "2",
                             "--out", str(out)], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            env=env, start_new_session=True)
    assert proc.stdout is not None
    seen = []
    deadline = time.monotonic() + 120
    for line in proc.stdout:
        seen.append(line)
        if sum("cells," in s for s in seen) >= after or time.monotonic() > deadline:
            break
    ended_first = proc.poll() is not None
    workers = children_of(proc.pid)
    os.killpg(proc.pid, signum)
    try:
        rest, _ = proc.communicate(timeout=60)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        for w in workers:
            with contextlib.suppress(ProcessLookupError):
                os.kill(w, signal.SIGKILL)
        raise AssertionError("the campaign did not end within 60 s of the signal:\n" + "".join(seen)) from None
    text = "".join(seen) + rest
    assert not ended_first, f"the campaign ended before the test's Ctrl-C (exit {proc.returncode}):\n{text}"
    assert proc.returncode == 128 + signum, text
    assert f"interrupted ({signal.Signals(signum).name}):" in text and "--resume" in text, text
    assert "Traceback" not in text, text
    done = rows(out / "results.csv")
    assert after <= len(done) < total, text
    assert len(list((out / "cells").glob("*/row.json"))) == len(done)
    # No worker left behind, in the campaign's group or out of it (multiprocessing's resource
    # tracker leaves once it sees the campaign gone: give it a moment).
    assert len(workers) >= 2, f"the pool's workers were not found: {workers}"
    deadline = time.monotonic() + 10.0
    while True:
        group = subprocess.run(["pgrep", "-g", str(proc.pid)], capture_output=True, text=True).stdout.split()
        left = group + [str(w) for w in workers if running(w)]
        if not left or time.monotonic() > deadline:
            break
        time.sleep(0.1)
    assert not left, f"processes of the campaign still running: {left}"
    assert np.isfinite([float(r["target_error_final_m"]) for r in done]).all()


def test_a_stop_signal_while_a_cell_is_recorded_waits_for_the_record(tmp_path: Path,
                                                                     monkeypatch: pytest.MonkeyPatch) -> None:
    """A signal that lands while a finished cell is being written (the window CI once hit: the
    row in results.csv, its row.json missing) takes effect once the cell is recorded whole."""
    import pliant_orchestrator.campaign as campaign_module

    data = small(repeats=2, grid={"finger_controller.target_control": ["pi"]})
    real = campaign_module._save_row

    def signalled_save(out_dir: Path, row: dict[str, Any]) -> None:
        os.kill(os.getpid(), signal.SIGTERM)  # the handler runs here, before the row is written
        real(out_dir, row)

    monkeypatch.setattr(campaign_module, "_save_row", signalled_save)
    before = signal.getsignal(signal.SIGTERM)
    out = tmp_path / "out"
    lines: list[str] = []
    code, info = run_campaign(parse_campaign(data, write(tmp_path, data)), out, say=lines.append)
    assert code == 128 + signal.SIGTERM, lines
    assert signal.getsignal(signal.SIGTERM) is before, "the campaign gives the handler back"
    assert len(info["rows"]) == len(rows(out / "results.csv")) == 1, lines
    assert [p.parent.name for p in (out / "cells").glob("*/row.json")] == [str(info["rows"][0]["cell"])]
    assert sum("cells," in line for line in lines) == 1 and any("interrupted (SIGTERM)" in x for x in lines), lines


@pytest.mark.graph
def test_a_graph_campaign_runs_each_cell_through_dds_on_its_own_domain(tmp_path: Path) -> None:
    """--graph: each cell is a `pliant run` (a probe graph here, seconds each) on a free domain;
    its summary.json is the cell's, and a run that misses its goal is a failed cell."""
    data = {"name": "smoke", "scenario": "sim_smoke",
            "grid": {"probe_a.complete_after_s": [1.0, 1.5]}, "set": {"probe_a.rate_hz": 20.0}}
    out = tmp_path / "out"
    code, _ = run_campaign(parse_campaign(data, write(tmp_path, data)), out, graph=True, say=lambda _: None)
    table = rows(out / "results.csv")
    assert code == 0 and [r["ok"] for r in table] == ["true", "true"], table
    beats = [float(r["probe_beats"]) for r in table]
    assert 10 <= beats[0] < beats[1], "a longer run, more heartbeats at 20 Hz"
    for r in table:
        summary = (out / "cells" / r["cell"] / "summary.json").read_text(encoding="utf-8")
        assert '"mode": "experiment"' not in summary and '"domain_id"' in summary
    domains = {json.loads((out / "cells" / r["cell"] / "summary.json").read_text())["domain_id"] for r in table}
    assert all(d != 0 for d in domains), "a free domain, not the default"
