"""``scripts/pliant bag …``: pliant_bag's commands plus the two that need the rest of Pliant.

The commands themselves live in :mod:`pliant_bag.cli` (``python -m pliant_bag`` runs them
alone). This module adds ``bag plot`` (each task's figures, :mod:`pliant_orchestrator.bagplot`)
and ``bag play --foxglove`` (a Foxglove bridge and the recorded task's markers beside the
player), which compose the live view and the reports that sit above the bag package.
"""

from __future__ import annotations

import argparse
import json
import signal
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

from pliant_bag.cli import Extensions, add_commands, ros_args

if TYPE_CHECKING:
    from pliant_bag.info import BagInfo


def _play_with_bridge(a: argparse.Namespace, play: Callable[[], int]) -> int:
    """Play with a Foxglove bridge beside the player (its own process, on this domain): it
    offers every played topic; with --clock its time is the bag's. A bag recorded by a Pliant
    run without the live view gets the task's markers drawn from the played topics."""
    if a.foxglove is None:
        return play()
    from pliant_bag.info import info
    from pliant_orchestrator.liveview import check_port

    check_port(a.foxglove_host, a.foxglove)
    about = info(Path(a.bag))  # read once: the clock and the markers
    # The clock: the player's (--clock), or the recorded run's own /clock, played with the rest.
    has_clock = any(t.name == "/clock" for t in about.topics)
    params: dict[str, Any] = {"port": a.foxglove, "host": a.foxglove_host, "sim_time": bool(a.clock) or has_clock,
                              "scan_period_s": 0.2}
    procs = [_node("pliant_viz.bridge:main", "foxglove_bridge", params)]
    markers = _bag_markers(about)
    if markers is not None:
        procs.append(_node("pliant_viz.markers:main", "task_markers", markers))
    try:
        return play()
    finally:
        for proc in procs:
            proc.send_signal(signal.SIGINT)
        for proc in procs:
            try:
                proc.wait(timeout=5.0)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()


def _node(target: str, name: str, params: dict[str, Any]) -> subprocess.Popen[bytes]:
    return subprocess.Popen([sys.executable, "-u", "-m", "pliant_orchestrator.entry", target, *ros_args(params),
                             "-r", f"__node:={name}"])


def _bag_markers(about: BagInfo) -> dict[str, Any] | None:
    """The task_markers parameters for a bag a Pliant run recorded (its ``pliant.scenario``),
    unless the bag holds the markers already; None for any other bag."""
    from pliant_orchestrator.liveview import markers_spec
    from pliant_orchestrator.scenario import load_scenario

    name = about.custom.get("pliant.scenario")
    if not name or any(t.name.endswith("/viz/markers") for t in about.topics):
        return None
    try:
        spec = markers_spec(load_scenario(name), False)  # wall time: the bridge stamps what it relays
    except Exception:  # a scenario this checkout does not have: the bag is played without markers
        return None
    if spec is None:
        return None
    params = dict(spec.parameters)
    try:  # what the recorded run's planners really had (its --set and --shape included)
        recorded = json.loads(about.custom.get("pliant.parameters", "{}"))
    except json.JSONDecodeError:
        recorded = {}
    for label, key in (("shape_planner", "desired_shape"), ("target_planner", "goal")):
        if key in params and key in (recorded.get(label) or {}):
            params[key] = recorded[label][key]
    return params


def _plot(bag: Path, out: Path) -> list[Path]:
    from pliant_orchestrator.bagplot import plot_bag

    return plot_bag(bag, out)


def _foxglove_args(p: argparse.ArgumentParser) -> None:
    from pliant_orchestrator.cli import add_foxglove_args

    add_foxglove_args(p, "watch the bag in Foxglove")


def add_parser(sub: Any) -> None:
    """Add ``bag`` and its commands to the top-level subparsers ``sub``."""
    bag = sub.add_parser("bag", help="record, play, inspect, export, plot and recover bags")
    add_commands(bag.add_subparsers(dest="bag_command", required=True),
                 Extensions(plot=_plot, play_args=_foxglove_args, play=_play_with_bridge))
