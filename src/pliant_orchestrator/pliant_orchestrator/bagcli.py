"""``scripts/pliant bag …``: record, play, info, export, plot, reindex, convert (tools of pliant_bag)."""

from __future__ import annotations

import argparse
import json
import subprocess
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from pliant_bag.info import BagInfo


def _ros_args(params: dict[str, Any]) -> list[str]:
    out = ["--ros-args"]
    for k, v in params.items():
        out += ["-p", f"{k}:={json.dumps(v)}"]
    return out


def git_revision() -> str:
    try:
        res = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, check=False,
                             cwd=Path(__file__).resolve().parent)
        return res.stdout.strip() or "unknown"
    except OSError:
        return "unknown"


def cmd_record(a: argparse.Namespace) -> int:
    from pliant_bag.recorder import main

    custom = {"pliant.git_revision": git_revision(), **dict(kv.split("=", 1) for kv in a.meta)}
    params: dict[str, Any] = {"storage": a.storage, "compression": a.compression, "all_topics": a.all,
                              "split_size_mb": a.split_size, "split_duration_s": a.split_duration,
                              "include": a.include, "exclude": a.exclude, "custom_data": json.dumps(custom),
                              "topics": ",".join(a.topics)}
    if a.output:
        params["output"] = a.output
    return main(["recorder", *_ros_args(params)])


def cmd_play(a: argparse.Namespace) -> int:
    from pliant_bag.player import main

    params: dict[str, Any] = {"bag": str(a.bag), "rate": a.rate, "loop": a.loop, "start_offset_s": a.start,
                              "duration_s": a.duration, "topics": ",".join(a.topics), "include": a.include,
                              "exclude": a.exclude, "remap": ",".join(a.remap), "clock": a.clock,
                              "start_paused": a.paused, "wait_for": ",".join(a.wait_for),
                              "wait_for_subscribers": a.wait_for_subscribers, "match_existing": not a.no_match_wait}
    if a.delay is not None:
        params["delay_s"] = a.delay
    if a.wait_timeout is not None:
        params["wait_timeout_s"] = a.wait_timeout
    if a.foxglove is None:
        return main(["player", *_ros_args(params)])
    return _play_with_bridge(a, lambda: main(["player", *_ros_args(params)]))


def _play_with_bridge(a: argparse.Namespace, play: Callable[[], int]) -> int:
    """Play with a Foxglove bridge beside the player (its own process, on this domain): it
    offers every played topic; with --clock its time is the bag's. A bag recorded by a Pliant
    run without the live view gets the task's markers drawn from the played topics."""
    import signal

    from pliant_orchestrator.liveview import check_port

    check_port(a.foxglove_host, a.foxglove)
    from pliant_bag.info import info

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
    import sys

    return subprocess.Popen([sys.executable, "-u", "-m", "pliant_orchestrator.entry", target, *_ros_args(params),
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


def cmd_info(a: argparse.Namespace) -> int:
    from pliant_bag.info import info

    i = info(Path(a.bag))
    print(i.to_json() if a.json else i.render())
    return 0


def cmd_export(a: argparse.Namespace) -> int:
    from pliant_bag.export import export

    n = export(Path(a.bag), a.topic, a.field or [], Path(a.out))
    print(f"wrote {n} rows of {a.topic} to {a.out}")
    return 0


def cmd_plot(a: argparse.Namespace) -> int:
    from pliant_orchestrator.bagplot import plot_bag

    out = Path(a.out) if a.out else Path(a.bag)
    figures = plot_bag(Path(a.bag), out)
    print("figures: " + (", ".join(str(f) for f in figures) if figures else "none (no known task topics in the bag)"))
    return 0 if figures else 1


def cmd_reindex(a: argparse.Namespace) -> int:
    from pliant_bag.reindex import reindex

    r = reindex(Path(a.bag))
    print(r.render(Path(a.bag)))
    return 1 if r.lost else 0


def cmd_convert(a: argparse.Namespace) -> int:
    from pliant_bag.convert import convert

    counts = convert(Path(a.bag), Path(a.output), storage=a.storage, compression=a.compression,
                     topics=a.topics, include=a.include, exclude=a.exclude, progress_every=100_000)
    print(f"wrote {sum(counts.values())} messages of {len(counts)} topics to {a.output}")
    for topic, n in sorted(counts.items()):
        print(f"  {topic}: {n}")
    return 0


def add_parser(sub: Any) -> None:
    bag = sub.add_parser("bag", help="record, play, inspect, export, plot and recover bags")
    bs = bag.add_subparsers(dest="bag_command", required=True)
    r = bs.add_parser("record", help="record topics into a new bag (Ctrl-C closes it)")
    r.add_argument("topics", nargs="*", help="topics (default: every contract topic)")
    r.add_argument("-o", "--output", help="bag directory to create")
    r.add_argument("--storage", choices=("mcap", "sqlite3"), default="mcap")
    r.add_argument("--compression", choices=("none", "zstd"), default="none")
    r.add_argument("--all", action="store_true", help="every topic in the graph")
    r.add_argument("--include", default="", help="regular expression topics must match")
    r.add_argument("--exclude", default="", help="regular expression of topics to leave out")
    r.add_argument("--meta", action="append", default=[], metavar="KEY=VALUE", help="custom metadata")
    r.add_argument("--split-size", type=float, default=0.0, metavar="MB", help="new file after this many MB")
    r.add_argument("--split-duration", type=float, default=0.0, metavar="S", help="new file after S seconds")
    r.set_defaults(func=cmd_record)
    p = bs.add_parser("play", help="publish a bag's messages with their recorded timing")
    p.add_argument("bag")
    p.add_argument("--rate", type=float, default=1.0)
    p.add_argument("--loop", action="store_true")
    p.add_argument("--start", type=float, default=0.0, help="start offset, s")
    p.add_argument("--duration", type=float, default=0.0, help="s of bag time (0 = all)")
    p.add_argument("--topics", nargs="*", default=[])
    p.add_argument("--include", default="")
    p.add_argument("--exclude", default="")
    p.add_argument("--remap", action="append", default=[], metavar="FROM:=TO")
    p.add_argument("--clock", action="store_true", help="publish /clock with the bag's time")
    p.add_argument("--paused", action="store_true", help="start paused (player/resume, player/step)")
    p.add_argument("--delay", type=float, default=None, metavar="S", help="wait at least S s before playing "
                   "(default 0.5)")
    p.add_argument("--wait-for", action="append", default=[], metavar="TOPIC[,TOPIC]",
                   help="wait until each topic has a matched subscriber")
    p.add_argument("--wait-for-subscribers", type=int, default=0, metavar="N",
                   help="wait until every played topic has N matched subscribers")
    p.add_argument("--wait-timeout", type=float, default=None, metavar="S",
                   help="play anyway (with a warning) after S s of waiting (default 30)")
    p.add_argument("--no-match-wait", action="store_true",
                   help="do not wait for the subscribers already in the graph to match (nor for discovery)")
    from pliant_orchestrator.cli import add_foxglove_args

    add_foxglove_args(p, "watch the bag in Foxglove")
    p.set_defaults(func=cmd_play)
    i = bs.add_parser("info", help="duration, topics, counts, rates, storage, size")
    i.add_argument("bag")
    i.add_argument("--json", action="store_true")
    i.set_defaults(func=cmd_info)
    e = bs.add_parser("export", help="chosen fields of one topic to CSV or NumPy (.npz)")
    e.add_argument("bag")
    e.add_argument("topic")
    e.add_argument("--field", action="append", help="dotted field, e.g. point.x or header (repeatable; "
                   "default: every field)")
    e.add_argument("--out", required=True, help="file.csv or file.npz")
    e.set_defaults(func=cmd_export)
    g = bs.add_parser("plot", help="the scenario figures from a bag alone")
    g.add_argument("bag")
    g.add_argument("--out", help="directory for the figures (default: the bag's)")
    g.set_defaults(func=cmd_plot)
    x = bs.add_parser("reindex", help="rebuild metadata.yaml, or recover a damaged bag (originals are kept)")
    x.add_argument("bag", help="bag directory or bare .mcap / .db3 file")
    x.set_defaults(func=cmd_reindex)
    c = bs.add_parser("convert", help="copy a bag: MCAP <-> sqlite3, compression, topic selection")
    c.add_argument("bag")
    c.add_argument("-o", "--output", required=True, help="new bag directory (never overwritten)")
    c.add_argument("--storage", choices=("mcap", "sqlite3"), default=None, help="default: the source's")
    c.add_argument("--compression", choices=("none", "zstd"), default="none")
    c.add_argument("--topics", nargs="*", default=[])
    c.add_argument("--include", default="", help="regular expression topics must match")
    c.add_argument("--exclude", default="", help="regular expression of topics to leave out")
    c.set_defaults(func=cmd_convert)
