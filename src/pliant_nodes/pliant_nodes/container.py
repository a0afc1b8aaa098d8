"""``pliant_container``: several nodes in one process (composition, as a ROS 2 component
container does), spun on one executor.

    pliant_container --spec JSON

``JSON`` is a list, one entry per node: ``{"label": L, "package": P, "executable": E,
"args": ["--ros-args", ...]}`` — ``args`` are the node's own command-line arguments exactly as
it would take them as a process of its own (node name, namespace, parameter files,
parameters, remappings), so each node keeps its name, namespace, parameters and topics. The
node class is the ``pliant.components`` entry point named ``E`` of distribution ``P``: every
node of ``pliant_nodes`` is registered there, and a plug-in package registers its own nodes the
same way. The orchestrator writes this command line from a scenario's ``container:`` entries.

The process spins the EventsExecutor when every node in it asks for it (their class's
``executor_kind``), else the SingleThreadedExecutor. It ends on SIGINT / SIGTERM, or when every
node has asked to exit; exit code 2 names the node that could not be created.
"""

from __future__ import annotations

import json
import sys
from functools import partial
from importlib import metadata
from typing import Any

from pliant_nodes.runtime import PliantNode, run_nodes

GROUP = "pliant.components"


class ContainerSpecError(ValueError):
    """The container's --spec is malformed or names a node no package registers."""


def component_class(package: str, executable: str) -> type[PliantNode]:
    """The node class registered as ``executable`` by distribution ``package``."""
    found = [ep for ep in metadata.entry_points(group=GROUP) if ep.name == executable
             and ep.dist is not None and ep.dist.name.replace("-", "_") == package.replace("-", "_")]
    if not found:
        known = sorted(f"{ep.dist.name.replace('-', '_') if ep.dist else '?'}/{ep.name}"
                       for ep in metadata.entry_points(group=GROUP))
        raise ContainerSpecError(f"no node {package}/{executable} is registered for composition "
                                 f"(entry point group {GROUP}); registered: {', '.join(known) or 'none'}")
    cls = found[0].load()
    if not (isinstance(cls, type) and issubclass(cls, PliantNode)):
        raise ContainerSpecError(f"{GROUP} entry point {package}/{executable} is not a PliantNode class")
    return cls


def parse_spec(text: str) -> list[tuple[str, type[PliantNode], list[str]]]:
    """(label, node class, node arguments) per entry of the ``--spec`` JSON."""
    try:
        entries: Any = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ContainerSpecError(f"--spec is not valid JSON: {exc}") from None
    if not isinstance(entries, list) or not entries:
        raise ContainerSpecError("--spec must be a non-empty JSON list of nodes")
    out = []
    for i, e in enumerate(entries):
        if not isinstance(e, dict) or not all(isinstance(e.get(k), str) for k in ("label", "package", "executable")):
            raise ContainerSpecError(f"--spec[{i}]: needs string fields label, package, executable")
        args = e.get("args", [])
        if not isinstance(args, list) or not all(isinstance(a, str) for a in args):
            raise ContainerSpecError(f"--spec[{i}] ({e['label']}): args must be a list of strings")
        out.append((e["label"], component_class(e["package"], e["executable"]), args))
    return out


def main(args: list[str] | None = None) -> int:
    argv = list(sys.argv if args is None else args)
    try:
        if "--spec" not in argv[1:] or argv.index("--spec", 1) + 1 >= len(argv):
            raise ContainerSpecError("usage: pliant_container --spec JSON")
        i = argv.index("--spec", 1)
        entries = parse_spec(argv[i + 1])
    except ContainerSpecError as exc:
        print(f"[FATAL] cannot start: {exc}", file=sys.stderr, flush=True)
        return 2
    rest = argv[:i] + argv[i + 2:]
    factories = [(label, partial(cls, cli_args=node_args, use_global_arguments=False))
                 for label, cls, node_args in entries]
    kind = "events" if all(cls.executor_kind == "events" for _, cls, _ in entries) else "single"
    print(f"[INFO] container: {len(entries)} nodes ({', '.join(label for label, _, _ in entries)}) "
          f"on the {kind} executor", flush=True)
    return run_nodes(factories, rest, executor_kind=kind)


if __name__ == "__main__":
    sys.exit(main())
