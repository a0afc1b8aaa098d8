"""The bag commands: record, play, info, export, reindex, convert.

``python -m pliant_bag COMMAND …`` runs them with this package alone (a robot PC that only
records needs nothing else). ``scripts/pliant bag`` is the same parser with two
:class:`Extensions` that need the rest of Pliant: ``bag plot`` (each task's figures) and
``bag play --foxglove`` (the live view beside the player).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pliant_core.errors import PliantError


@dataclass(frozen=True)
class Extensions:
    """What a caller adds to the bag commands.

    Attributes:
        plot: the figures of the bag at the first path, written into the second; with it the
            ``plot`` command exists.
        play_args: adds options to the ``play`` parser.
        play: runs the player (the callable it gets) with whatever those options ask for
            beside it, and returns the exit code.
    """

    plot: Callable[[Path, Path], list[Path]] | None = None
    play_args: Callable[[argparse.ArgumentParser], None] | None = None
    play: Callable[[argparse.Namespace, Callable[[], int]], int] | None = None


def ros_args(params: dict[str, Any]) -> list[str]:
    """``--ros-args -p name:=value …`` for a node's parameters (values as JSON, which YAML reads)."""
    out = ["--ros-args"]
    for k, v in params.items():
        out += ["-p", f"{k}:={json.dumps(v)}"]
    return out


def git_revision() -> str:
    """The git revision of this checkout, or ``unknown`` outside one (an installed package)."""
    try:
        res = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, check=False,
                             cwd=Path(__file__).resolve().parent)
        return res.stdout.strip() or "unknown"
    except OSError:
        return "unknown"


def _record(a: argparse.Namespace) -> int:
    from pliant_bag.recorder import main

    custom = {"pliant.git_revision": git_revision(), **dict(kv.split("=", 1) for kv in a.meta)}
    params: dict[str, Any] = {"storage": a.storage, "compression": a.compression, "all_topics": a.all,
                              "split_size_mb": a.split_size, "split_duration_s": a.split_duration,
                              "include": a.include, "exclude": a.exclude, "custom_data": json.dumps(custom),
                              "topics": ",".join(a.topics)}
    if a.output:
        params["output"] = a.output
    return main(["recorder", *ros_args(params)])


def _play(a: argparse.Namespace, ext: Extensions) -> int:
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

    def play() -> int:
        return main(["player", *ros_args(params)])

    return ext.play(a, play) if ext.play is not None else play()


def _info(a: argparse.Namespace) -> int:
    from pliant_bag.info import info

    i = info(Path(a.bag))
    print(i.to_json() if a.json else i.render())
    return 0


def _export(a: argparse.Namespace) -> int:
    from pliant_bag.export import export

    n = export(Path(a.bag), a.topic, a.field or [], Path(a.out))
    print(f"wrote {n} rows of {a.topic} to {a.out}")
    return 0


def _plot(a: argparse.Namespace, ext: Extensions) -> int:
    assert ext.plot is not None  # the command exists only with it
    out = Path(a.out) if a.out else Path(a.bag)
    figures = ext.plot(Path(a.bag), out)
    print("figures: " + (", ".join(str(f) for f in figures) if figures else "none (no known task topics in the bag)"))
    return 0 if figures else 1


def _reindex(a: argparse.Namespace) -> int:
    from pliant_bag.reindex import reindex

    r = reindex(Path(a.bag))
    print(r.render(Path(a.bag)))
    return 1 if r.lost else 0


def _convert(a: argparse.Namespace) -> int:
    from pliant_bag.convert import convert

    counts = convert(Path(a.bag), Path(a.output), storage=a.storage, compression=a.compression,
                     topics=a.topics, include=a.include, exclude=a.exclude, progress_every=100_000)
    print(f"wrote {sum(counts.values())} messages of {len(counts)} topics to {a.output}")
    for topic, n in sorted(counts.items()):
        print(f"  {topic}: {n}")
    return 0


def add_commands(bs: Any, ext: Extensions | None = None) -> None:
    """Add the bag commands to the subparsers ``bs``; each sets ``func`` (namespace -> exit code)."""
    ext = ext or Extensions()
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
    r.set_defaults(func=_record)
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
    if ext.play_args is not None:
        ext.play_args(p)
    p.set_defaults(func=lambda a: _play(a, ext))
    i = bs.add_parser("info", help="duration, topics, counts, rates, storage, size")
    i.add_argument("bag")
    i.add_argument("--json", action="store_true")
    i.set_defaults(func=_info)
    e = bs.add_parser("export", help="chosen fields of one topic to CSV or NumPy (.npz)")
    e.add_argument("bag")
    e.add_argument("topic")
    e.add_argument("--field", action="append", help="dotted field, e.g. point.x or header (repeatable; "
                   "default: every field)")
    e.add_argument("--out", required=True, help="file.csv or file.npz")
    e.set_defaults(func=_export)
    if ext.plot is not None:
        g = bs.add_parser("plot", help="the scenario figures from a bag alone")
        g.add_argument("bag")
        g.add_argument("--out", help="directory for the figures (default: the bag's)")
        g.set_defaults(func=lambda a: _plot(a, ext))
    x = bs.add_parser("reindex", help="rebuild metadata.yaml, or recover a damaged bag (originals are kept)")
    x.add_argument("bag", help="bag directory or bare .mcap / .db3 file")
    x.set_defaults(func=_reindex)
    c = bs.add_parser("convert", help="copy a bag: MCAP <-> sqlite3, compression, topic selection")
    c.add_argument("bag")
    c.add_argument("-o", "--output", required=True, help="new bag directory (never overwritten)")
    c.add_argument("--storage", choices=("mcap", "sqlite3"), default=None, help="default: the source's")
    c.add_argument("--compression", choices=("none", "zstd"), default="none")
    c.add_argument("--topics", nargs="*", default=[])
    c.add_argument("--include", default="", help="regular expression topics must match")
    c.add_argument("--exclude", default="", help="regular expression of topics to leave out")
    c.set_defaults(func=_convert)


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m pliant_bag``: the bag commands without the rest of Pliant."""
    parser = argparse.ArgumentParser(prog="python -m pliant_bag", description=__doc__.splitlines()[0],
                                     epilog="bag plot and bag play --foxglove: scripts/pliant bag (they need "
                                            "the rest of Pliant)")
    add_commands(parser.add_subparsers(dest="command", required=True))
    return run_command(parser.parse_args(argv), "pliant_bag")


def run_command(args: argparse.Namespace, prog: str) -> int:
    """Run a parsed command (``args.func``) and give its exit code.

    A PliantError is printed as ``PROG: error: …`` (exit 2), Ctrl-C exits 130, and output
    whose reader left (``bag info --json | head``) ends quietly with 141, as a pipe allows:
    later writes (at exit, the interpreter flushes stdout) go nowhere instead of raising again.
    """
    try:
        return int(args.func(args))
    except PliantError as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:
        try:
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        except OSError:
            pass
        return 141


if __name__ == "__main__":
    sys.exit(main())
