"""The ``pliant`` command line (``scripts/pliant`` sets up the environment, then runs this)."""

from __future__ import annotations

import argparse
import dataclasses
import math
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

from pliant_core.errors import PliantError

DEFAULT_SCENARIO = "shape_ellipse"


def free_domain(look_s: float = 1.0, tries: int = 20, candidates: list[int] | None = None) -> int:
    """A domain id in 1–101 on which discovery shows no node for ``look_s`` (candidates drawn
    from this process's id, so that runs started together try different ones first)."""
    import random

    import rclpy
    from rclpy.context import Context

    if candidates is None:
        candidates = random.Random(os.getpid()).sample(range(1, 102), tries)
    for domain in candidates:
        ctx = Context()
        rclpy.init(context=ctx, domain_id=domain)
        try:
            node = rclpy.create_node("pliant_domain_probe", context=ctx)
            deadline = time.monotonic() + look_s
            busy = False
            while time.monotonic() < deadline and not busy:
                busy = any(n != "pliant_domain_probe" for n, _ in node.get_node_names_and_namespaces())
                time.sleep(0.05)
            node.destroy_node()
        finally:
            rclpy.shutdown(context=ctx)
        if not busy:
            return domain
    raise PliantError(f"--domain-id auto: every one of the {len(candidates)} domains tried had nodes running")


def _domain(value: str | None) -> int:
    raw = value if value is not None else os.environ.get("ROS_DOMAIN_ID", "0")
    if raw == "auto":
        domain = free_domain()
        print(f"[pliant] --domain-id auto: ROS_DOMAIN_ID={domain} (no node seen there for 1 s)", flush=True)
        return domain
    try:
        domain = int(raw)
    except ValueError:
        raise PliantError(f"domain id must be an integer 0–232, got {raw!r}") from None
    if not 0 <= domain <= 232:
        raise PliantError(f"domain id must be in 0–232 (0–101 are safe on Linux), got {domain}")
    return domain


def _scenario(args: argparse.Namespace) -> Any:
    from pliant_orchestrator.paramcheck import check_override_names
    from pliant_orchestrator.scenario import apply_overrides, load_scenario, parse_override, shape_override

    sets = args.set or []
    live = [t for t in sets if parse_override(t)[0] in ("foxglove_bridge", "task_markers")]
    scenario = apply_overrides(load_scenario(args.scenario), [t for t in sets if t not in live],
                               getattr(args, "duration", None))
    if args.shape:
        scenario = shape_override(scenario, args.shape)
    if getattr(args, "foxglove", None) is not None:  # drawing the desired shape the run will have
        from pliant_orchestrator.liveview import with_live_view

        scenario = apply_overrides(with_live_view(scenario, args.foxglove, args.foxglove_host), live)
    elif live:
        raise PliantError(f"--set {live[0]}: the live-view nodes run only with --foxglove")
    check_override_names(scenario, [parse_override(t)[:2] for t in sets])
    return scenario


def cmd_run(args: argparse.Namespace) -> int:
    from pliant_orchestrator.paramcheck import check_scenario
    from pliant_orchestrator.run import RunOptions, run_scenario, with_recorder
    from pliant_orchestrator.rundir import default_run_dir
    from pliant_orchestrator.scenario import describe

    scenario = _scenario(args)
    if args.no_expect:
        scenario = dataclasses.replace(scenario, expect=())
        print("[pliant] --no-expect: the scenario's expectations are not judged", flush=True)
    if not (math.isfinite(args.stop_timeout) and 0 < args.stop_timeout <= 600):
        raise PliantError(f"--stop-timeout must be a number of seconds in (0, 600], got {args.stop_timeout!r}")
    run_dir = Path(args.run_dir) if args.run_dir else default_run_dir(scenario)
    if args.record:
        scenario = with_recorder(scenario, run_dir, storage=args.record_storage)
    check_scenario(scenario)  # every value against its node's table, before anything starts
    print(f"[pliant] scenario {scenario.name}: {describe(scenario)}", flush=True)
    result = run_scenario(
        scenario,
        RunOptions(
            domain_id=_domain(args.domain_id),
            run_dir=run_dir,
            discovery="subnet" if args.network_discovery else args.discovery,
            peers=_peers(args.peers),
            only=_only(args, scenario),
            ends_run=args.ends_run,
            run_id=args.run_id or "",
            sigint_timeout_s=args.stop_timeout,
            sigterm_timeout_s=args.stop_timeout,
            echo_nodes=not args.quiet,
        ),
    )
    if not result.clean_teardown:  # summary written and printed; do not wait on a hung DDS thread
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(result.exit_code)
    return result.exit_code


def cmd_fuzz(args: argparse.Namespace) -> int:
    from pliant_orchestrator.fuzz import fuzz_scenario
    from pliant_orchestrator.paramcheck import check_scenario
    from pliant_orchestrator.run import RunOptions, run_scenario
    from pliant_orchestrator.rundir import default_run_dir

    scenario = _scenario(args)
    if args.end_timeout is not None:
        if not (math.isfinite(args.end_timeout) and 0 < args.end_timeout <= 3600):
            raise PliantError(f"--end-timeout must be a number of seconds in (0, 3600], got {args.end_timeout!r}")
        scenario = dataclasses.replace(scenario, end=dataclasses.replace(scenario.end, timeout_s=args.end_timeout))
    check_scenario(scenario)
    if not 0 <= args.seed < 2**31:
        raise PliantError(f"--seed must be an integer in 0–{2**31 - 1}, got {args.seed}")
    run_dir = Path(args.run_dir) if args.run_dir else default_run_dir(scenario).with_name(
        default_run_dir(scenario).name + "-fuzz")
    domain = _domain(args.domain_id)

    def one(s: Any, d: Path) -> Any:
        return run_scenario(s, RunOptions(domain_id=domain, run_dir=d, echo_nodes=not args.quiet))

    def say(line: str) -> None:
        print(f"[pliant fuzz] {line}", flush=True)

    params: dict[str, Any] = {"seed": args.seed}
    if args.per_topic:
        params["per_topic"] = args.per_topic
    topics = [t.strip() for t in args.topics.split(",") if t.strip()] if args.topics else None
    code, _ = fuzz_scenario(scenario, run_dir, one, say=say, params=params, topics=topics,
                            baseline=args.baseline, clean_run=not args.no_baseline)
    return code


def cmd_experiment(args: argparse.Namespace) -> int:
    from pliant_orchestrator.experiment import run_experiment
    from pliant_orchestrator.rundir import default_run_dir

    scenario = _scenario(args)
    run_dir = Path(args.run_dir) if args.run_dir else default_run_dir(scenario)
    code, _ = run_experiment(scenario, run_dir, say=lambda line: print(f"[pliant] {line}", flush=True),
                             seeds=args.seeds, command_delay_s=args.command_delay)
    return code


def cmd_campaign(args: argparse.Namespace) -> int:
    from pliant_orchestrator.campaign import (
        check_jobs,
        default_out_dir,
        load_campaign,
        resume_campaign,
        run_campaign,
    )

    jobs = check_jobs(args.jobs)
    if args.resume:
        out_dir = Path(args.resume)
        campaign = resume_campaign(out_dir)
        if args.file and load_campaign(args.file).name != campaign.name:
            raise PliantError(f"--resume {out_dir} holds campaign {campaign.name!r}, not {args.file!r}")
    elif args.file:
        campaign = load_campaign(args.file)
        out_dir = Path(args.out) if args.out else default_out_dir(campaign)
        if (out_dir / "cells").is_dir():
            raise PliantError(f"{out_dir} holds a campaign's runs already: --resume {out_dir} to go on with it, "
                              "or another --out")
    else:
        raise PliantError("campaign: give a campaign file (or a shipped campaign's name), or --resume DIR")
    code, _ = run_campaign(campaign, out_dir, jobs=jobs, graph=args.graph, figures=args.figures,
                           say=lambda line: print(f"[pliant campaign] {line}", flush=True))
    return code


def cmd_scenarios(_args: argparse.Namespace) -> int:
    import yaml

    from pliant_orchestrator.scenario import available_scenarios, scenario_path

    for name in available_scenarios():
        data = yaml.safe_load(scenario_path(name).read_text(encoding="utf-8")) or {}
        default = " (default)" if name == DEFAULT_SCENARIO else ""
        desc = str(data.get("description") or "").strip().splitlines()
        print(f"{name:<28}{desc[0] if desc else ''}{default}")
    return 0


def cmd_doctor(args: argparse.Namespace) -> int:
    from pliant_orchestrator.doctor import answer, check_peers, doctor
    from pliant_orchestrator.hosts import discovery_env

    domain = _domain(args.domain_id)
    peers = _peers(args.peers)
    if args.answer:
        os.environ.update(discovery_env(args.discovery, peers))
        return answer(domain, args.duration)
    code = doctor(domain, timeout_s=args.timeout)  # (on this host: it sets discovery to localhost)
    if not peers:
        return code
    os.environ.update(discovery_env(args.discovery, peers))
    return check_peers(domain, list(peers), timeout_s=args.timeout) or code


def cmd_docs(args: argparse.Namespace) -> int:
    from pliant_orchestrator.docs import update_readme
    from pliant_orchestrator.scenario import project_root
    from pliant_viz.layouts import write_layouts

    changed = update_readme(check=args.check)
    layouts = write_layouts(project_root() / "config" / "foxglove", check=args.check)
    root = project_root()
    if args.check and (changed or layouts):
        stale = [str(p.relative_to(root)) for p in changed] + [str(p.name) for p in layouts]
        print(f"out of date with the code and msg_definitions/contract.yaml: {', '.join(stale)}: run scripts/pliant "
              f"docs", file=sys.stderr)
        return 1
    updated = ", ".join(str(p.relative_to(root)) for p in changed)
    print("README tables " + ("are current" if not changed else f"updated: {updated}") + "; Foxglove layouts "
          + ("are current" if not layouts else f"written: {', '.join(p.name for p in layouts)}"))
    return 0


def cmd_test(args: argparse.Namespace) -> int:
    from pliant_orchestrator.scenario import project_root

    root = project_root()
    py = sys.executable
    steps: list[tuple[str, list[str]]] = [
        ("ruff", [py, "-m", "ruff", "check", "src", "tests", "scripts"]),
        ("mypy", [py, "-m", "mypy"]),
        ("pytest", [py, "-m", "pytest", *args.pytest_args]),
    ]
    if args.fast:
        steps = steps[2:]
    t0 = time.monotonic()
    for name, cmd in steps:
        print(f"[pliant test] {name}: {' '.join(cmd[2:])}", flush=True)
        t = time.monotonic()
        code = subprocess.run(cmd, cwd=root, check=False).returncode
        print(f"[pliant test] {name} finished in {time.monotonic() - t:.1f} s with exit code {code}", flush=True)
        if name == "pytest" and code == 5:
            print("[pliant test] pytest collected no tests: that is a failure", file=sys.stderr)
            return 1
        if code != 0:
            return code
    print(f"[pliant test] all checks passed in {time.monotonic() - t0:.1f} s", flush=True)
    return 0


def bench_names() -> list[str]:
    from pliant_orchestrator.scenario import project_root

    return sorted(p.stem for p in (project_root() / "scripts" / "bench").glob("*.py") if not p.stem.startswith("_"))


def cmd_bench(args: argparse.Namespace) -> int:
    from pliant_orchestrator.scenario import project_root

    script = project_root() / "scripts" / "bench" / f"{args.name}.py"
    if args.name not in bench_names():
        raise PliantError(f"unknown benchmark {args.name!r}; available: {', '.join(bench_names())}")
    return subprocess.run([sys.executable, str(script), *args.bench_args], check=False).returncode


def add_host_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--discovery", choices=("localhost", "subnet"), default="localhost",
                   help="how far DDS discovery looks: this host only (default) or the local network (multicast)")
    p.add_argument("--peers", metavar="HOST[,HOST]", help="other hosts discovery always asks (ROS_STATIC_PEERS: "
                   "where multicast does not reach; default: the environment's ROS_STATIC_PEERS)")
    p.add_argument("--only", metavar="NODE[,NODE]", help="start only these nodes of the scenario here; the others "
                   "run on other hosts (external): readiness waits for them in the graph")
    p.add_argument("--ends-run", action="store_true", help="with --only: this host judges the run's end and says "
                   "so on /pliant/run; the hosts without it end when it does")
    p.add_argument("--run-id", help="with --only: the run id all hosts share (default: <scenario>@domain<N>)")


def _only(args: argparse.Namespace, scenario: Any) -> tuple[str, ...]:
    """``--only``'s nodes, plus the tools this host's own options add (recorder, live view)."""
    only = tuple(n.strip() for n in (args.only or "").split(",") if n.strip())
    if not only:
        return ()
    tools = {"recorder", "foxglove_bridge", "task_markers"} & {n.name for n in scenario.nodes}
    return only + tuple(sorted(t for t in tools if t not in only))


def _peers(text: str | None) -> tuple[str, ...]:
    raw = text if text is not None else os.environ.get("ROS_STATIC_PEERS", "")
    peers = tuple(p.strip() for p in raw.replace(";", ",").split(",") if p.strip())
    for peer in peers:
        if any(c.isspace() for c in peer) or "/" in peer:
            raise PliantError(f"--peers: {peer!r} is not a host name or address")
    return peers


def add_foxglove_args(p: argparse.ArgumentParser, what: str) -> None:
    p.add_argument("--foxglove", type=int, nargs="?", const=8765, default=None, metavar="PORT",
                   help=f"{what}: a Foxglove WebSocket server on PORT (default 8765; 0 = any free port), "
                        f"every topic of the graph plus the task's markers")
    p.add_argument("--foxglove-host", default="127.0.0.1", metavar="ADDR",
                   help="address the Foxglove server listens on (default 127.0.0.1: this host only; "
                        "0.0.0.0: every interface)")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="pliant", description="Pliant: run, test and inspect the node graph.")
    sub = p.add_subparsers(dest="command", required=True)

    r = sub.add_parser("run", help=f"run a scenario's node graph (default: {DEFAULT_SCENARIO})")
    r.add_argument("scenario", nargs="?", default=DEFAULT_SCENARIO, help="scenario name or YAML path")
    r.add_argument("--set", action="append", metavar="NODE.PARAM=VALUE", help="override a node parameter")
    r.add_argument("--duration", type=float, help="override the run's duration, s")
    r.add_argument("--domain-id", help="ROS_DOMAIN_ID, or auto: one where no node runs (default: from the "
                   "environment, else 0)")
    r.add_argument("--run-dir", help="run directory (default runs/<timestamp>-<scenario>/)")
    r.add_argument("--stop-timeout", type=float, default=5.0, help="s to wait after SIGINT and after SIGTERM")
    r.add_argument("--network-discovery", action="store_true", help="the same as --discovery subnet")
    add_host_args(r)
    r.add_argument("--quiet", action="store_true", help="do not echo node output (it is still logged)")
    r.add_argument("--no-expect", action="store_true",
                   help="do not judge the scenario's expectations (a partial run, e.g. a --duration shorter "
                        "than the task); summary.json says they were skipped")
    r.add_argument("--record", action="store_true", help="record every contract topic into <run dir>/bag")
    r.add_argument("--record-storage", choices=("mcap", "sqlite3"), default="mcap")
    add_foxglove_args(r, "watch the run live in Foxglove")
    r.add_argument("--shape", help="desired shape (JSON) for every shape_planner, e.g. '{\"kind\": \"square\", "
                   "\"side\": 0.09}'")
    r.set_defaults(func=cmd_run)

    e = sub.add_parser("experiment", help="run a scenario's core in one process, without DDS (deterministic)")
    e.add_argument("scenario", nargs="?", default=DEFAULT_SCENARIO)
    e.add_argument("--set", action="append", metavar="NODE.PARAM=VALUE")
    e.add_argument("--run-dir")
    e.add_argument("--shape", help="desired shape (JSON) for every shape_planner")
    e.add_argument("--seeds", type=int, default=0, metavar="N",
                   help="needle scenarios: N seeded feasible targets (curvature error alternating +/-20 %%)")
    e.add_argument("--command-delay", type=float, default=0.0, metavar="S",
                   help="shape scenarios: each finger command takes effect S seconds after the state it answers "
                        "(a real loop's latency; 0-1 s, default 0): how much delay the gains tolerate")
    e.set_defaults(func=cmd_experiment)

    f = sub.add_parser("fuzz", help="run a scenario clean, then with bad messages on every topic its nodes "
                       "subscribe to; judge that nothing died, moved or hung")
    f.add_argument("scenario", nargs="?", default=DEFAULT_SCENARIO, help="scenario name or YAML path")
    f.add_argument("--set", action="append", metavar="NODE.PARAM=VALUE", help="override a node parameter")
    f.add_argument("--seed", type=int, default=0, help="seed of the fuzzer's random choices (default 0)")
    f.add_argument("--per-topic", type=int, default=0, metavar="N", help="at most N bad messages per topic "
                   "(a seeded choice; default: every variant)")
    f.add_argument("--topics", metavar="NAME[,NAME]", help="fuzz only these of the scenario's input topics "
                   "(resolved names, e.g. /needle/joint_states)")
    f.add_argument("--baseline", metavar="RUN_DIR|experiment", help="take the clean run from this earlier run "
                   "directory, or from the scenario in experiment mode (about a second)")
    f.add_argument("--no-baseline", action="store_true", help="no clean run (the motion check is left out)")
    f.add_argument("--end-timeout", type=float, help="override the scenario's end timeout, s (wall)")
    f.add_argument("--domain-id", help="ROS_DOMAIN_ID, or auto (default: from the environment, else 0)")
    f.add_argument("--run-dir", help="directory for both runs and fuzz_report.json "
                   "(default runs/<timestamp>-<scenario>-fuzz/)")
    f.add_argument("--quiet", action="store_true", help="do not echo node output (it is still logged)")
    f.set_defaults(func=cmd_fuzz, shape=None)

    c = sub.add_parser("campaign", help="run a scenario over a grid of parameters and seeded draws: results.csv, "
                       "summary.md (per condition: n, pass rate, median / p95 / max) and plots")
    c.add_argument("file", nargs="?", help="campaign file (YAML) or a shipped campaign's name (config/campaigns)")
    c.add_argument("--jobs", type=int, help="experiment-mode runs at once (default: the cores)")
    c.add_argument("--resume", metavar="DIR", help="go on with the campaign in DIR: run only its unfinished cells")
    c.add_argument("--graph", action="store_true", help="graph runs (real DDS), one at a time, each on a free "
                   "domain id, instead of experiment mode")
    c.add_argument("--out", metavar="DIR", help="output directory (default campaigns/<timestamp>-<name>/)")
    c.add_argument("--figures", action="store_true", help="also make each run's own figures (slower)")
    c.set_defaults(func=cmd_campaign)

    s = sub.add_parser("scenarios", help="list the scenarios, one line each")
    s.set_defaults(func=cmd_scenarios)

    d = sub.add_parser("doctor", help="check ROS 2, the RMW and that two processes can talk")
    d.add_argument("--domain-id")
    d.add_argument("--timeout", type=float, default=15.0)
    d.add_argument("--peers", metavar="HOST[,HOST]", help="also check a pub/sub round trip to each of these hosts "
                   "(each running `scripts/pliant doctor --answer`) and print its latency")
    d.add_argument("--discovery", choices=("localhost", "subnet"), default="localhost",
                   help="discovery range for --peers / --answer (default localhost: the peers are asked directly)")
    d.add_argument("--answer", action="store_true", help="answer other hosts' `doctor --peers` pings (give "
                   "--peers naming them, or --discovery subnet)")
    d.add_argument("--duration", type=float, default=0.0, metavar="S", help="with --answer: stop after S s "
                   "(default: until Ctrl-C)")
    d.set_defaults(func=cmd_doctor)

    g = sub.add_parser("docs", help="regenerate the READMEs' topic and parameter tables and the Foxglove layouts")
    g.add_argument("--check", action="store_true", help="only check; exit 1 if out of date")
    g.set_defaults(func=cmd_docs)

    b = sub.add_parser("bench", help="run a benchmark from scripts/bench (e.g. sim)")
    b.add_argument("name", help=f"the benchmark: one of {', '.join(bench_names())} "
                   "(`bench NAME --help` says what it measures and its options)")
    b.add_argument("bench_args", nargs=argparse.REMAINDER)
    b.set_defaults(func=cmd_bench)

    from pliant_orchestrator.introspect import add_parsers as add_introspection_parsers

    add_introspection_parsers(sub)
    from pliant_orchestrator.bagcli import add_parser as add_bag_parser

    add_bag_parser(sub)

    t = sub.add_parser("test", help="ruff, mypy and the whole pytest suite")
    t.add_argument("--fast", action="store_true", help="pytest only")
    t.set_defaults(func=cmd_test, pytest_args=[])  # any further arguments go to pytest
    return p


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args, extra = parser.parse_known_args(argv)
    if extra:
        if args.command != "test":
            parser.error(f"unrecognized arguments: {' '.join(extra)}")
        args.pytest_args = extra  # e.g. scripts/pliant test -k shape -x
    from pliant_bag.cli import run_command

    return run_command(args, "pliant")


if __name__ == "__main__":
    import faulthandler
    import signal

    # `kill -USR1 PID` writes every thread's stack to stderr and the command goes on: the
    # evidence of a hang, taken without stopping it (the test harness asks for it on timeout).
    faulthandler.register(signal.SIGUSR1, all_threads=True)
    sys.exit(main())
