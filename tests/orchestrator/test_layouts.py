"""The shipped Foxglove layouts are current, and every topic and message path they show
exists: a contract topic, and fields of its type."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from pliant_bag.types import typestore
from pliant_core.contract import load_contract
from pliant_viz.layouts import TASKS, write_layouts

ROOT = Path(__file__).resolve().parents[2]
FOLDER = ROOT / "config" / "foxglove"


def test_shipped_layouts_are_current() -> None:
    stale = write_layouts(FOLDER, check=True)
    assert not stale, f"{[p.name for p in stale]} out of date: run scripts/pliant docs"


def contract_type(name: str) -> str:
    """The type of a graph topic name (relative contract names in any namespace)."""
    for t in load_contract().topics.values():
        if name == t.name or (not t.name.startswith("/") and re.fullmatch(rf"(/[^/]+)*/{re.escape(t.name)}", name)):
            return t.type
    raise AssertionError(f"{name} is not a contract topic")


def field_exists(msgtype: str | None, path: list[str]) -> bool:
    """Whether ``a.b[0].c`` names fields, one inside the other, of ``msgtype``."""
    store = typestore()
    for part in path:
        if msgtype is None:  # a field of a number
            return False
        fields = dict(store.fielddefs[msgtype][1])
        entry = fields.get(re.sub(r"\[[^\]]*\]$", "", part))  # data[0], data[:]
        if entry is None:
            return False
        kind, detail = int(entry[0]), entry[1]
        if kind in (3, 4):  # array, sequence: the element's type
            kind, detail = int(detail[0][0]), detail[0][1]
        msgtype = detail if kind == 2 else None  # 2: a message type by name; 1: a base type
    return True


@pytest.mark.parametrize("task", TASKS)
def test_every_topic_and_plot_path_of_a_layout_exists(task: str) -> None:
    layout = json.loads((FOLDER / f"{task}.json").read_text())
    shown = 0
    for pid, cfg in layout["configById"].items():
        for topic in cfg.get("topics", {}):
            assert contract_type(topic) == "visualization_msgs/msg/MarkerArray", (pid, topic)
            shown += 1
        if "topicToRender" in cfg:
            assert contract_type(cfg["topicToRender"]) == "diagnostic_msgs/msg/DiagnosticStatus", pid
        for series in cfg.get("paths", []):
            m = re.fullmatch(r"(/[\w/]+?)\.([\w.\[\]:]+)", series["value"])
            assert m, series["value"]
            assert field_exists(contract_type(m.group(1)), m.group(2).split(".")), series["value"]
            shown += 1
    assert shown >= 3
    assert field_exists("geometry_msgs/msg/Vector3Stamped", ["vector", "x"])
    assert not field_exists("geometry_msgs/msg/Vector3Stamped", ["vector", "w"])  # the check can fail
