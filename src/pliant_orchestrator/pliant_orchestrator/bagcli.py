"""``scripts/pliant bag …``: record, play, info, export, plot, reindex (tools of pliant_bag)."""

from __future__ import annotations

import argparse
import json
import subprocess
from pathlib import Path
from typing import Any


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
                              "start_paused": a.paused}
    return main(["player", *_ros_args(params)])


def cmd_info(a: argparse.Namespace) -> int:
    from pliant_bag.bagfile import info, summary_json

    i = info(Path(a.bag))
    print(summary_json(i) if a.json else i.render())
    return 0


def cmd_export(a: argparse.Namespace) -> int:
    from pliant_bag.bagfile import export

    n = export(Path(a.bag), a.topic, a.field, Path(a.out))
    print(f"wrote {n} rows of {a.topic} to {a.out}")
    return 0


def cmd_plot(a: argparse.Namespace) -> int:
    from pliant_orchestrator.bagplot import plot_bag

    out = Path(a.out) if a.out else Path(a.bag)
    figures = plot_bag(Path(a.bag), out)
    print("figures: " + (", ".join(str(f) for f in figures) if figures else "none (no known task topics in the bag)"))
    return 0 if figures else 1


def cmd_reindex(a: argparse.Namespace) -> int:
    from pliant_bag.bagfile import recover

    r = recover(Path(a.bag))
    print(f"recovered {a.bag} ({r.storage}{', the last chunk was incomplete' if r.truncated else ''}); the damaged "
          f"files are kept in {a.bag}.damaged")
    for topic, (typ, n) in sorted(r.topics.items()):
        print(f"  {topic} [{typ}]: {n} messages")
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
    p.set_defaults(func=cmd_play)
    i = bs.add_parser("info", help="duration, topics, counts, rates, storage, size")
    i.add_argument("bag")
    i.add_argument("--json", action="store_true")
    i.set_defaults(func=cmd_info)
    e = bs.add_parser("export", help="chosen fields of one topic to CSV or NumPy (.npz)")
    e.add_argument("bag")
    e.add_argument("topic")
    e.add_argument("--field", action="append", required=True, help="dotted field, e.g. point.x (repeatable)")
    e.add_argument("--out", required=True, help="file.csv or file.npz")
    e.set_defaults(func=cmd_export)
    g = bs.add_parser("plot", help="the scenario figures from a bag alone")
    g.add_argument("bag")
    g.add_argument("--out", help="directory for the figures (default: the bag's)")
    g.set_defaults(func=cmd_plot)
    x = bs.add_parser("reindex", help="recover a bag whose writer was killed (rewrites metadata)")
    x.add_argument("bag")
    x.set_defaults(func=cmd_reindex)
