"""Generated parts of the READMEs, so they cannot drift from the code: the topics table (top
README, from the contract) and the nodes' parameter tables (pliant_nodes' README)."""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

from pliant_core.contract import Contract, TopicSpec, load_contract
from pliant_orchestrator.scenario import project_root

BEGIN = "<!-- BEGIN topics: generated from msg_definitions/contract.yaml by `scripts/pliant docs` -->"
END = "<!-- END topics -->"
PBEGIN = "<!-- BEGIN parameters: generated from the nodes' parameter tables by `scripts/pliant docs` -->"
PEND = "<!-- END parameters -->"


def _cell(text: str) -> str:
    return text.replace("|", "\\|").replace("\n", " ")


def topics_markdown(contract: Contract, topics: Iterable[TopicSpec] | None = None) -> str:
    """The README's topics table, generated so that it cannot drift from the contract."""
    rows = [
        "| topic | type | QoS | units | frame | rate | publishers | subscribers |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for t in topics if topics is not None else contract.topics.values():
        q = t.qos
        qos = f"{q.reliability}, {q.durability}, depth {q.depth}"
        rate = "on event" if t.rate_hz == 0 else f"{t.rate_hz:g} Hz"
        rows.append(
            f"| `{t.name}` | `{t.type}` | {qos} | {_cell(t.units)} | {_cell(t.frame) or '—'} | {rate} "
            f"| {', '.join(t.publishers) or '—'} | {', '.join(t.subscribers) or '—'} |"
        )
    rows.append("")
    rows.append("| service | type | servers | clients |")
    rows.append("|---|---|---|---|")
    for s in contract.services.values():
        rows.append(
            f"| `{s.name}` | `{s.type}` | {', '.join(s.servers) or '—'} | {', '.join(s.clients) or '—'} |"
        )
    return "\n".join(rows) + "\n"


def _fmt(value: object) -> str:
    text = repr(value) if not isinstance(value, str) else (f"`{value}`" if value else "`\"\"`")
    return text.replace("|", "\\|")


def parameters_markdown() -> str:
    """One table per node, from the same ``Param`` tables the nodes declare."""
    from pliant_bag.player import PLAYER_PARAMS
    from pliant_bag.recorder import RECORDER_PARAMS
    from pliant_core.deformable.config import SIM_PARAMS
    from pliant_core.fuzz import FUZZ_PARAMS
    from pliant_core.needle import task as needle
    from pliant_core.pacing import PACING_PARAMS
    from pliant_core.shape.task import CONTROLLER_PARAMS, LIVE_GAINS, PLANNER_PARAMS
    from pliant_core.target_point.task import CONTROL_PARAMS as TARGET_CONTROL
    from pliant_core.target_point.task import LIVE_GAINS as TARGET_LIVE
    from pliant_core.target_point.task import PLANNER_PARAMS as TARGET_PLANNER
    from pliant_drivers.fingers import SimFingers
    from pliant_drivers.serial_actuator import SerialNeedleActuator
    from pliant_drivers.tracker import NdiTracker
    from pliant_nodes.deformable_sim import NODE_PARAMS as SIM_NODE
    from pliant_nodes.finger_driver import DRIVER_PARAMS as FINGER_DRIVER
    from pliant_nodes.needle_ekf import NODE_PARAMS as EKF_NODE
    from pliant_nodes.needle_monitor import NODE_PARAMS as MONITOR_NODE
    from pliant_nodes.shape_planner import NODE_PARAMS as PLANNER_NODE
    from pliant_nodes.target_finger_controller import NODE_PARAMS as TARGET_FINGER_NODE
    from pliant_viz.params import BRIDGE_PARAMS, MARKER_PARAMS

    sections = [
        ("deformable_sim", "pliant_nodes/deformable_sim.py", {**SIM_NODE, **SIM_PARAMS}),
        ("shape_planner", "pliant_nodes/shape_planner.py (also reads the object parameters above)",
         {**PLANNER_PARAMS, **PLANNER_NODE}),
        ("finger_controller", "pliant_nodes/finger_controller.py, the shape task's; it also reads the object "
         "parameters above", CONTROLLER_PARAMS),
        ("target_finger_controller", "pliant_nodes/target_finger_controller.py, the target task's (nodes named "
         "finger_controller)", {**TARGET_FINGER_NODE, **TARGET_CONTROL}),
        ("target_planner", "pliant_nodes/target_planner.py", TARGET_PLANNER),
        ("needle_actuator", "pliant_nodes/needle_actuator.py (+ backend serial: pliant_drivers/serial_actuator.py)",
         {**needle.ACTUATOR_PARAMS, **PACING_PARAMS, **SerialNeedleActuator.PARAMS}),
        ("magnetic_tracker", "pliant_nodes/magnetic_tracker.py (+ backend ndi: pliant_drivers/tracker.py)",
         {**needle.TRACKER_PARAMS, **NdiTracker.PARAMS}),
        ("needle_ekf", "pliant_nodes/needle_ekf.py", {**needle.EKF_PARAMS, **EKF_NODE}),
        ("needle_controller", "pliant_nodes/needle_controller.py", needle.CONTROLLER_PARAMS),
        ("needle_target", "pliant_nodes/needle_target.py", needle.TARGET_PARAMS),
        ("needle_monitor", "pliant_nodes/needle_monitor.py (simulation only)", MONITOR_NODE),
        ("finger_driver", "pliant_nodes/finger_driver.py (+ backend sim: pliant_drivers/fingers.py)",
         {**FINGER_DRIVER, **SimFingers.PARAMS}),
        ("recorder", "pliant_bag/recorder.py", RECORDER_PARAMS),
        ("player", "pliant_bag/player.py", PLAYER_PARAMS),
        ("fuzzer", "pliant_nodes/fuzzer.py; `pliant fuzz` adds it to a run", FUZZ_PARAMS),
        ("foxglove_bridge", "pliant_viz/bridge.py; `--foxglove` adds it", BRIDGE_PARAMS),
        ("task_markers", "pliant_viz/markers.py; `--foxglove` adds it", MARKER_PARAMS),
    ]
    live = {"finger_controller": set(LIVE_GAINS), "target_finger_controller": set(TARGET_LIVE)}
    out = []
    for node, where, table in sections:
        out += [f"### `{node}` ({where})", "", "| parameter | default | range | meaning |", "|---|---|---|---|"]
        for name, p in table.items():
            rng = " \\| ".join(p.choices) if p.choices else (
                f"{p.lo:g} – {p.hi:g}" if p.lo is not None and p.hi is not None else "")
            mark = " **(live)**" if name in live.get(node, ()) else ""
            out.append(f"| `{name}` | {_fmt(p.default)} | {rng} | {p.description.replace('|', '/')}{mark} |")
        out.append("")
    return "\n".join(out)


def _replace(text: str, begin: str, end: str, body: str) -> str:
    if begin not in text or end not in text:
        raise ValueError(f"the README lacks the markers {begin!r} … {end!r}")
    head, rest = text.split(begin, 1)
    _, tail = rest.split(end, 1)
    return f"{head}{begin}\n{body}{end}{tail}"


def render_readme(text: str) -> str:
    """The top README with its topics table regenerated."""
    return _replace(text, BEGIN, END, topics_markdown(load_contract()))


def render_nodes_readme(text: str) -> str:
    """pliant_nodes' README with its parameter tables regenerated."""
    return _replace(text, PBEGIN, PEND, parameters_markdown())


def generated() -> list[tuple[Path, object]]:
    """(file, its renderer) for every README with generated parts."""
    root = project_root()
    return [(root / "README.md", render_readme), (root / "src" / "pliant_nodes" / "README.md", render_nodes_readme)]


def update_readme(*, check: bool = False) -> list[Path]:
    """Rewrite the generated tables; returns the files that changed (with ``check``, only reports)."""
    changed = []
    for path, render in generated():
        text = path.read_text(encoding="utf-8")
        new = render(text)  # type: ignore[operator]
        if new != text:
            changed.append(path)
            if not check:
                path.write_text(new, encoding="utf-8")
    return changed
