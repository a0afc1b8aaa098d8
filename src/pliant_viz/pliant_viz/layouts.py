"""The Foxglove layouts shipped in ``config/foxglove/`` (one per task), built with
foxglove-sdk's layout types so that their format is the SDK's, not hand-written JSON.
``scripts/pliant docs`` writes them; a test checks that the shipped files are current.

They are written as the app exports layouts (``configById`` and a mosaic of splits), the
form its *Import from file…* reads.

Each layout: a 3-D panel following the ``world`` frame with the task's markers
(``viz/markers``) and a 10 cm grid; plots of the task's numbers; the run's diagnostics
(``/pliant/metrics`` and the task's status topics).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import foxglove.layouts as fl

TASKS = ("shape", "target", "needle")


def _series(path: str, label: str) -> fl.PlotSeries:
    return fl.PlotSeries(value=path, label=label, enabled=True, timestamp_method="receiveTime")


def _plot(title: str, series: list[fl.PlotSeries], y_label: str) -> fl.PlotPanel:
    return fl.PlotPanel(title=title, config=fl.PlotConfig(paths=series, show_legend=True, legend_display="top",
                                                          x_axis_val="timestamp", y_axis_label=y_label))


def _scene(distance: float, topics: list[str], *, phi: float = 0.0, perspective: bool = False) -> fl.ThreeDeePanel:
    """A view onto the world x–y plane from above (planar tasks), or at ``phi`` degrees from
    the vertical (the needle)."""
    grid = fl.BaseRendererGridLayerSettings(layer_id="foxglove.Grid", instance_id="grid", label="Grid 1 cm",
                                            visible=True, frame_id="world", size=0.2, divisions=20, line_width=0.5,
                                            color="#9090a0")
    return fl.ThreeDeePanel(title="Scene", config=fl.ThreeDeeConfig(
        follow_mode="follow-none", fixed_frame="world",
        camera_state=fl.ThreeDeeCameraState(distance=distance, perspective=perspective, phi=phi,
                                            target=(0.0, 0.0, 0.0), theta_offset=0.0),
        topics={t: fl.BaseRendererRosMarkerTopicSettings(visible=True) for t in topics},
        layers={"grid": grid}))


def _diagnostics(topic: str) -> fl.DiagnosticsSummaryPanel:
    return fl.DiagnosticsSummaryPanel(title=f"Status: {topic}",
                                      config=fl.DiagnosticsSummaryConfig(topic_to_render=topic, sort_by_level=True))


def _split(direction: str, *items: tuple[float, fl.BasePanel | fl.SplitContainer]) -> fl.SplitContainer:
    return fl.SplitContainer(direction=direction,  # type: ignore[arg-type]
                             items=[fl.SplitItem(proportion=p, content=c) for p, c in items])


def layout(task: str) -> fl.Layout:
    if task == "shape":
        scene = _scene(0.3, ["/viz/markers"])
        plots = _split("column", (1, _plot("RMS shape error", [_series("/shape/rms_error.data", "RMS error (m)")],
                                           "m")),
                       (1, _plot("Contact errors", [_series("/shape/contact_errors.data[:]", "per contact (m)")], "m")))
        status = "/sim/status"
    elif task == "target":
        scene = _scene(0.2, ["/viz/markers"])
        energies = [_series(f"/finger_{k}/target/port.vector.x", f"finger {k}") for k in range(3)]
        plots = _split("column",
                       (1, _plot("Target error", [_series("/viz/task_values.data[0]", "to the goal (m)"),
                                                  _series("/viz/task_values.data[1]", "to the reference (m)")], "m")),
                       (1, _plot("Passivity observer energy", energies, "J")))
        status = "/sim/status"
    elif task == "needle":
        scene = _scene(0.35, ["/viz/markers"], phi=60.0, perspective=True)
        plots = _split("column",
                       (1, _plot("Distance to the target", [_series("/viz/task_values.data[0]", "estimate (m)"),
                                                            _series("/viz/task_values.data[1]", "truth (m)")], "m")),
                       (1, _plot("EKF consistency", [_series("/viz/task_values.data[3]", "pose NEES (6 DoF)")],
                                 "NEES")))
        status = "/needle/ekf_diagnostics"
    else:
        raise ValueError(f"unknown task {task!r}; one of {TASKS}")
    right = _split("column", (3, plots), (1, _diagnostics(status)), (1, _diagnostics("/pliant/metrics")))
    return fl.Layout(content=_split("row", (3, scene), (2, right)))


# The app's panel type names in an exported layout, for the SDK's.
_APP_PANELS = {"ThreeDee": "3D", "Plot": "Plot", "DiagnosticsSummary": "DiagnosticSummary"}


def app_layout(task: str) -> dict[str, Any]:
    """The layout as the app exports it (and *Layout → Import from file…* reads it):
    ``configById`` per panel and a binary mosaic of splits; the SDK's n-way splits become
    nested two-way ones with the same proportions."""
    config: dict[str, Any] = {}

    def convert(node: dict[str, Any]) -> Any:
        if node["type"] == "panel":
            kind = _APP_PANELS[node["panelType"]]
            pid = f"{kind}!{task}{len(config) + 1}"
            config[pid] = {**node["config"], "foxglovePanelTitle": node.get("title", kind)}
            return pid
        items = node["items"]
        if len(items) == 1:
            return convert(items[0]["content"])
        total = sum(float(i["proportion"]) for i in items)
        rest = {"type": "split", "direction": node["direction"], "items": items[1:]}
        return {"first": convert(items[0]["content"]), "second": convert(rest), "direction": node["direction"],
                "splitPercentage": round(100.0 * float(items[0]["proportion"]) / total, 3)}

    mosaic = convert(json.loads(layout(task).to_json())["content"])
    return {"configById": config, "globalVariables": {}, "userNodes": {}, "linkedGlobalVariables": [],
            "playbackConfig": {"speed": 1.0}, "layout": mosaic}


def layout_json(task: str) -> str:
    return json.dumps(app_layout(task), indent=2) + "\n"


def write_layouts(folder: Path, *, check: bool = False) -> list[Path]:
    """Write ``<task>.json`` for every task; returns the files that were out of date (with
    ``check``, nothing is written)."""
    stale = []
    for task in TASKS:
        path = folder / f"{task}.json"
        text = layout_json(task)
        if not path.is_file() or path.read_text(encoding="utf-8") != text:
            stale.append(path)
            if not check:
                folder.mkdir(parents=True, exist_ok=True)
                path.write_text(text, encoding="utf-8")
    return stale
