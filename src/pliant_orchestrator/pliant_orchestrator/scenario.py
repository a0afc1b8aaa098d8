"""Scenario files: which nodes to start, with what parameters, and when the run ends.

Pure Python (no rclpy): a scenario is loaded, validated and resolved before anything starts,
so a malformed file fails with one clear message and no process is left half-started.
"""

from __future__ import annotations

import json
import math
import os
import re
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from importlib import metadata
from pathlib import Path
from typing import Any

import yaml

from pliant_core.contract import Contract, load_contract
from pliant_orchestrator.errors import ScenarioError
from pliant_orchestrator.expectations import Expectation, parse_expectations
from pliant_orchestrator.tasks import task_names

CLOCKS = ("wall", "sim")
_NODE_NAME_RE = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")
_NS_RE = re.compile(r"^(/[A-Za-z_][A-Za-z0-9_]*)*/?$")
_NODE_KEYS = {
    "name", "package", "executable", "namespace", "params_files", "parameters", "remappings",
    "required", "respawn", "respawn_max", "respawn_delay_s", "description", "container",
}
# The node settings that belong to its process: the nodes of one container must agree on them.
PROCESS_SETTINGS = ("required", "respawn", "respawn_max", "respawn_delay_s")
COMPONENT_GROUP = "pliant.components"  # node classes a container can create (pliant_nodes.container)
_TOP_KEYS = {"name", "description", "nodes", "ready", "end", "record", "progress_metric", "report", "expect"}
_READY_KEYS = {"timeout_s", "topics", "call"}
_END_KEYS = {"duration_s", "clock", "on_complete", "timeout_s"}


def project_root() -> Path:
    """The Pliant source tree ($PLIANT_ROOT, or found from this file)."""
    env = os.environ.get("PLIANT_ROOT")
    if env:
        return Path(env)
    for parent in Path(__file__).resolve().parents:
        if (parent / "config" / "scenarios").is_dir() and (parent / "msg_definitions").is_dir():
            return parent
    return Path.cwd()


def config_dir() -> Path:
    return project_root() / "config"


@dataclass(frozen=True)
class NodeSpec:
    name: str
    package: str
    executable: str
    namespace: str = ""
    params_files: tuple[Path, ...] = ()
    parameters: Mapping[str, Any] = field(default_factory=dict)
    remappings: Mapping[str, str] = field(default_factory=dict)
    required: bool = True
    respawn: bool = False
    respawn_max: int = 3
    respawn_delay_s: float = 0.5
    container: str = ""  # the container process it shares with other nodes; "" = a process of its own

    @property
    def fqns(self) -> tuple[str, ...]:
        """The fully qualified names of the nodes this spec's process hosts."""
        return (self.fqn,)

    @property
    def label(self) -> str:
        """Unique, file-name-safe name: ``name`` at the root, ``ns.name`` in a namespace."""
        return self.fqn.lstrip("/").replace("/", ".")

    @property
    def contract_names(self) -> tuple[str, str]:
        """The names the contract may list this node under: its node name and its executable."""
        return self.name, self.executable

    @property
    def fqn(self) -> str:
        ns = self.namespace.rstrip("/")
        if ns and not ns.startswith("/"):
            ns = "/" + ns
        return f"{ns}/{self.name}"


def _matches(key: str, spec: NodeSpec) -> bool:
    return key in ("/**", spec.name, "/" + spec.name, spec.fqn, spec.fqn.lstrip("/"))


def resolved_parameters(spec: NodeSpec) -> dict[str, Any]:
    """Parameters as the node will see them: its files in order, then the overrides."""
    merged: dict[str, Any] = {}
    for f in spec.params_files:
        data = yaml.safe_load(f.read_text(encoding="utf-8")) or {}
        for key, block in data.items():
            if isinstance(block, dict) and _matches(str(key), spec):
                merged.update(block.get("ros__parameters") or {})
    merged.update(spec.parameters)
    return merged


@dataclass(frozen=True)
class ContainerSpec:
    """One process hosting several nodes of the scenario (their ``container:`` name); it is
    started, supervised, respawned and stopped as one, with the members' process settings
    (``PROCESS_SETTINGS``), which must agree: each is read from its first node."""

    name: str
    nodes: tuple[NodeSpec, ...]

    @property
    def label(self) -> str:
        return self.name

    @property
    def fqns(self) -> tuple[str, ...]:
        return tuple(n.fqn for n in self.nodes)

    @property
    def required(self) -> bool:
        return self.nodes[0].required

    @property
    def respawn(self) -> bool:
        return self.nodes[0].respawn

    @property
    def respawn_max(self) -> int:
        return self.nodes[0].respawn_max

    @property
    def respawn_delay_s(self) -> float:
        return self.nodes[0].respawn_delay_s


ProcessSpec = NodeSpec | ContainerSpec


@dataclass(frozen=True)
class ReadySpec:
    timeout_s: float = 30.0
    topics: tuple[str, ...] = ()
    call: tuple[str, ...] = ()  # contract service ids (std_srvs/Trigger) called once ready


@dataclass(frozen=True)
class EndSpec:
    duration_s: float | None = None
    clock: str = "wall"
    on_complete: tuple[str, ...] = ()
    timeout_s: float = 600.0


@dataclass(frozen=True)
class Scenario:
    name: str
    description: str
    nodes: tuple[NodeSpec, ...]
    ready: ReadySpec
    end: EndSpec
    record: Mapping[str, Any]
    progress_metric: str | None
    path: Path | None = None
    report: str | None = None
    expect: tuple[Expectation, ...] = ()

    def processes(self) -> tuple[ProcessSpec, ...]:
        """The processes to start, in the order of the nodes: a node of its own, or a container
        (at the place of its first node) hosting every node that names it."""
        out: list[ProcessSpec] = []
        seen: set[str] = set()
        for n in self.nodes:
            if not n.container:
                out.append(n)
            elif n.container not in seen:
                seen.add(n.container)
                out.append(ContainerSpec(n.container, tuple(m for m in self.nodes if m.container == n.container)))
        return tuple(out)

    def node(self, name: str) -> NodeSpec:
        for n in self.nodes:
            if name in (n.label, n.name):
                return n
        raise ScenarioError(
            f"scenario {self.name!r} has no node {name!r}; nodes: {', '.join(n.name for n in self.nodes)}"
        )

    def resolve(self, name: str, listed: tuple[str, ...]) -> list[str]:
        """A contract name, fully resolved: a relative one in the namespace of every scenario
        node named in ``listed`` (by executable or node name), else in the root namespace."""
        if name.startswith("/"):
            return [name]
        spaces = sorted({n.fqn.rsplit("/", 1)[0] for n in self.nodes if set(n.contract_names) & set(listed)})
        return [f"{ns}/{name}" for ns in spaces or [""]]

    def ready_topics(self, contract: Contract) -> list[tuple[str, str]]:
        """(topic id, fully resolved name) for each readiness topic; a relative name resolves
        in the namespace of every scenario node the contract lists as its publisher."""
        return [(t, name) for t in self.ready.topics
                for name in self.resolve(contract.topic(t).name, contract.topic(t).publishers)]

    def ready_calls(self, contract: Contract) -> list[tuple[str, str]]:
        """(service id, fully resolved name) for each service to call once the graph is ready;
        a relative name resolves in the namespace of every scenario node serving it."""
        return [(c, name) for c in self.ready.call
                for name in self.resolve(contract.service(c).name, contract.service(c).servers)]

    def to_dict(self) -> dict[str, Any]:
        """The fully resolved scenario, as written to the run directory."""
        return {
            "name": self.name,
            "description": self.description,
            "source": str(self.path) if self.path else None,
            "nodes": [
                {
                    "name": n.name, "package": n.package, "executable": n.executable,
                    "namespace": n.namespace, "params_files": [str(p) for p in n.params_files],
                    "parameters": dict(n.parameters), "remappings": dict(n.remappings),
                    "required": n.required, "respawn": n.respawn, "respawn_max": n.respawn_max,
                    "respawn_delay_s": n.respawn_delay_s, "container": n.container or None,
                }
                for n in self.nodes
            ],
            "ready": {"timeout_s": self.ready.timeout_s, "topics": list(self.ready.topics),
                      "call": list(self.ready.call)},
            "end": {
                "duration_s": self.end.duration_s, "clock": self.end.clock,
                "on_complete": list(self.end.on_complete), "timeout_s": self.end.timeout_s,
            },
            "record": dict(self.record),
            "progress_metric": self.progress_metric,
            "report": self.report,
            "expect": {m: {e.op: e.bound for e in self.expect if e.metric == m}
                       for m in dict.fromkeys(e.metric for e in self.expect)},
        }


def _type(value: Any, types: type | tuple[type, ...], where: str, what: str) -> Any:
    if isinstance(value, bool) and bool not in (types if isinstance(types, tuple) else (types,)):
        raise ScenarioError(f"{where}: must be {what}, got {value!r}")
    if not isinstance(value, types):
        raise ScenarioError(f"{where}: must be {what}, got {value!r}")
    return value


def _positive(value: Any, where: str, *, allow_zero: bool = False) -> float:
    _type(value, (int, float), where, "a number")
    v = float(value)
    if not math.isfinite(v) or v < 0 or (v == 0 and not allow_zero):
        raise ScenarioError(f"{where}: must be a finite number {'>=' if allow_zero else '>'} 0, got {value!r}")
    return v


def _param_value(value: Any, where: str) -> Any:
    scalar = (bool, int, float, str)
    if isinstance(value, scalar):
        return value
    if isinstance(value, list) and all(isinstance(v, scalar) for v in value):
        kinds = {type(v) for v in value}
        if len(kinds) > 1 and kinds != {int, float}:
            raise ScenarioError(f"{where}: a list parameter must hold one type, got {value!r}")
        return value
    raise ScenarioError(f"{where}: a parameter must be a bool, int, float, string or a list of one of those")


def executable_command(package: str, executable: str) -> list[str]:
    """The argv prefix that starts ``executable`` of ``package``.

    Looks in the Python metadata (pip or editable install, and colcon's egg-info) for a
    console script of that distribution, then in the ament prefixes (lib/<package>/<exe>).
    """
    try:
        dist = metadata.distribution(package)
    except metadata.PackageNotFoundError:
        dist = None
    if dist is not None:
        for ep in dist.entry_points:
            if ep.group == "console_scripts" and ep.name == executable:
                return [_python(), "-u", "-m", "pliant_orchestrator.entry", ep.value]
        names = sorted(ep.name for ep in dist.entry_points if ep.group == "console_scripts")
        raise ScenarioError(
            f"package {package!r} has no executable {executable!r}; it has: {', '.join(names) or 'none'}"
        )
    for prefix in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep):
        candidate = Path(prefix) / "lib" / package / executable
        if prefix and candidate.is_file() and os.access(candidate, os.X_OK):
            return [str(candidate)]
    raise ScenarioError(f"package {package!r} is not installed (no Python distribution or ament prefix has it)")


def _python() -> str:
    import sys

    return sys.executable


def _node(entry: Any, i: int, where0: str, cfg: Path) -> NodeSpec:
    where = f"{where0}: nodes[{i}]"
    if not isinstance(entry, Mapping):
        raise ScenarioError(f"{where}: must be a mapping with name, package, executable")
    unknown = set(entry) - _NODE_KEYS
    if unknown:
        raise ScenarioError(f"{where}: unknown field(s) {sorted(unknown)}; allowed: {sorted(_NODE_KEYS)}")
    for key in ("name", "package", "executable"):
        if key not in entry:
            raise ScenarioError(f"{where}: missing required field {key!r}")
        _type(entry[key], str, f"{where}.{key}", "a string")
    name = entry["name"]
    where = f"{where0}: node {name!r}"
    if not _NODE_NAME_RE.match(name):
        raise ScenarioError(f"{where}: name must match [A-Za-z_][A-Za-z0-9_]*")
    ns = _type(entry.get("namespace", ""), str, f"{where}.namespace", "a string")
    if ns and not _NS_RE.match(ns if ns.startswith("/") else "/" + ns):
        raise ScenarioError(f"{where}.namespace: {ns!r} is not a valid ROS namespace")
    files = _type(entry.get("params_files", []), list, f"{where}.params_files", "a list of paths")
    paths: list[Path] = []
    for f in files:
        _type(f, str, f"{where}.params_files", "a list of paths")
        p = Path(f) if Path(f).is_absolute() else cfg / f
        if not p.is_file():
            raise ScenarioError(f"{where}.params_files: {f!r} does not exist (looked for {p})")
        try:
            content = yaml.safe_load(p.read_text(encoding="utf-8"))
        except yaml.YAMLError as exc:
            raise ScenarioError(f"{where}.params_files: {p} is malformed YAML: {exc}") from None
        if content is not None and not isinstance(content, Mapping):
            raise ScenarioError(f"{where}.params_files: {p} must map node names (or /**) to "
                                f"{{ros__parameters: {{...}}}}, its top level is a {type(content).__name__}")
        paths.append(p)
    params = _type(entry.get("parameters", {}) or {}, Mapping, f"{where}.parameters", "a mapping")
    params = {str(k): _param_value(v, f"{where}.parameters.{k}") for k, v in params.items()}
    remaps = _type(entry.get("remappings", {}) or {}, Mapping, f"{where}.remappings", "a mapping from → to")
    for k, v in remaps.items():
        _type(k, str, f"{where}.remappings", "a mapping of strings")
        _type(v, str, f"{where}.remappings", "a mapping of strings")
    respawn_max = _type(entry.get("respawn_max", 3), int, f"{where}.respawn_max", "an integer")
    if respawn_max < 0:
        raise ScenarioError(f"{where}.respawn_max: must be >= 0, got {respawn_max}")
    try:
        executable_command(entry["package"], entry["executable"])
    except ScenarioError as exc:
        raise ScenarioError(f"{where}: {exc}") from None
    container = _type(entry.get("container", ""), str, f"{where}.container", "a container name")
    if container:
        if not _NODE_NAME_RE.match(container):
            raise ScenarioError(f"{where}.container: {container!r} must match [A-Za-z_][A-Za-z0-9_]*")
        if not component_registered(entry["package"], entry["executable"]):
            raise ScenarioError(f"{where}.container: {entry['package']}/{entry['executable']} cannot be composed: "
                                f"its package registers no {COMPONENT_GROUP} entry point of that name")
    return NodeSpec(
        container=container,
        name=name,
        package=entry["package"],
        executable=entry["executable"],
        namespace=ns,
        params_files=tuple(paths),
        parameters=params,
        remappings=dict(remaps),
        required=_type(entry.get("required", True), bool, f"{where}.required", "true or false"),
        respawn=_type(entry.get("respawn", False), bool, f"{where}.respawn", "true or false"),
        respawn_max=respawn_max,
        respawn_delay_s=_positive(entry.get("respawn_delay_s", 0.5), f"{where}.respawn_delay_s", allow_zero=True),
    )


def component_registered(package: str, executable: str) -> bool:
    """Whether distribution ``package`` registers ``executable`` for composition."""
    try:
        dist = metadata.distribution(package)
    except metadata.PackageNotFoundError:
        return False
    return any(ep.group == COMPONENT_GROUP and ep.name == executable for ep in dist.entry_points)


def _check_containers(nodes: tuple[NodeSpec, ...], where0: str) -> None:
    labels = {n.label for n in nodes}
    for name in dict.fromkeys(n.container for n in nodes if n.container):
        members = [n for n in nodes if n.container == name]
        if name in labels:
            raise ScenarioError(f"{where0}: container {name!r} has the name of a node; name it apart "
                                "(its log is logs/<container>.log)")
        for key in PROCESS_SETTINGS:
            values = {getattr(n, key) for n in members}
            if len(values) > 1:
                raise ScenarioError(f"{where0}: the nodes of container {name!r} disagree on {key} "
                                    f"({', '.join(f'{n.label}: {getattr(n, key)}' for n in members)}): "
                                    "a container starts, respawns and stops as one process")


def parse_scenario(data: Any, *, path: Path | None = None, cfg: Path | None = None,
                   contract: Contract | None = None) -> Scenario:
    where0 = str(path) if path else "scenario"
    cfg = cfg if cfg is not None else config_dir()
    if not isinstance(data, Mapping):
        raise ScenarioError(f"{where0}: top level must be a mapping with 'nodes'")
    unknown = set(data) - _TOP_KEYS
    if unknown:
        raise ScenarioError(f"{where0}: unknown key(s) {sorted(unknown)}; allowed: {sorted(_TOP_KEYS)}")
    name = _type(data.get("name", path.stem if path else "scenario"), str, f"{where0}: name", "a string")
    nodes_raw = data.get("nodes")
    if not isinstance(nodes_raw, list) or not nodes_raw:
        raise ScenarioError(f"{where0}: 'nodes' must be a non-empty list")
    nodes = tuple(_node(e, i, where0, cfg) for i, e in enumerate(nodes_raw))
    seen: set[str] = set()
    for n in nodes:
        if n.fqn in seen:
            raise ScenarioError(f"{where0}: two nodes are named {n.fqn!r}")
        seen.add(n.fqn)
    _check_containers(nodes, where0)

    contract = contract if contract is not None else load_contract()
    ready_raw = _type(data.get("ready", {}) or {}, Mapping, f"{where0}: ready", "a mapping")
    unknown = set(ready_raw) - _READY_KEYS
    if unknown:
        raise ScenarioError(f"{where0}: ready: unknown key(s) {sorted(unknown)}; allowed: {sorted(_READY_KEYS)}")
    topics = _type(ready_raw.get("topics", []), list, f"{where0}: ready.topics", "a list of contract topic ids")
    for t in topics:
        if not isinstance(t, str) or t not in contract.topics:
            raise ScenarioError(
                f"{where0}: ready.topics: {t!r} is not a topic id of the contract "
                f"(known: {', '.join(sorted(contract.topics))})"
            )
    calls = _type(ready_raw.get("call", []), list, f"{where0}: ready.call", "a list of contract service ids")
    for c in calls:
        if not isinstance(c, str) or c not in contract.services or contract.services[c].type != "std_srvs/srv/Trigger":
            triggers = sorted(k for k, v in contract.services.items() if v.type == "std_srvs/srv/Trigger")
            raise ScenarioError(f"{where0}: ready.call: {c!r} is not a Trigger service id of the contract "
                                f"(known: {', '.join(triggers)})")
    ready = ReadySpec(
        timeout_s=_positive(ready_raw.get("timeout_s", 30.0), f"{where0}: ready.timeout_s"),
        topics=tuple(topics), call=tuple(calls),
    )

    end_raw = _type(data.get("end", {}) or {}, Mapping, f"{where0}: end", "a mapping")
    unknown = set(end_raw) - _END_KEYS
    if unknown:
        raise ScenarioError(f"{where0}: end: unknown key(s) {sorted(unknown)}; allowed: {sorted(_END_KEYS)}")
    duration = end_raw.get("duration_s")
    duration_v = None if duration is None else _positive(duration, f"{where0}: end.duration_s")
    clock = end_raw.get("clock", "wall")
    if clock not in CLOCKS:
        raise ScenarioError(f"{where0}: end.clock must be one of {CLOCKS}, got {clock!r}")
    on_complete = end_raw.get("on_complete", [])
    if isinstance(on_complete, str):
        on_complete = [on_complete]
    _type(on_complete, list, f"{where0}: end.on_complete", "a node name or a list of node names")
    names = {n.name for n in nodes} | {n.label for n in nodes}
    for c in on_complete:
        if c not in names:
            raise ScenarioError(
                f"{where0}: end.on_complete names unknown node {c!r}; nodes: {', '.join(sorted(names))}"
            )
    if duration_v is None and not on_complete:
        raise ScenarioError(f"{where0}: end needs duration_s or on_complete (or both)")
    end = EndSpec(
        duration_s=duration_v,
        clock=clock,
        on_complete=tuple(on_complete),
        timeout_s=_positive(end_raw.get("timeout_s", 600.0), f"{where0}: end.timeout_s"),
    )
    record = _type(data.get("record", {}) or {}, Mapping, f"{where0}: record", "a mapping")
    progress = data.get("progress_metric")
    if progress is not None:
        _type(progress, str, f"{where0}: progress_metric", "a metric name")
    report = data.get("report")
    if report is not None and report not in task_names():
        raise ScenarioError(f"{where0}: report must be one of {task_names()}, got {report!r}")
    return Scenario(
        expect=parse_expectations(data.get("expect"), where0),
        report=report,
        name=name,
        description=_type(data.get("description", ""), str, f"{where0}: description", "a string"),
        nodes=nodes,
        ready=ready,
        end=end,
        record=dict(record),
        progress_metric=progress,
        path=path,
    )


def scenario_path(name_or_path: str) -> Path:
    p = Path(name_or_path)
    if p.suffix in (".yaml", ".yml") and p.is_file():
        return p
    candidate = config_dir() / "scenarios" / f"{name_or_path}.yaml"
    if candidate.is_file():
        return candidate
    raise ScenarioError(
        f"unknown scenario {name_or_path!r}; available: {', '.join(available_scenarios()) or 'none'}"
    )


def available_scenarios() -> list[str]:
    d = config_dir() / "scenarios"
    return sorted(p.stem for p in d.glob("*.yaml")) if d.is_dir() else []


def load_scenario(name_or_path: str) -> Scenario:
    path = scenario_path(name_or_path)
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except yaml.YAMLError as exc:
        raise ScenarioError(f"{path}: malformed YAML: {exc}") from None
    return parse_scenario(data, path=path)


def parse_override(text: str) -> tuple[str, str, Any]:
    """``node.param=value`` → (node, param, YAML-typed value)."""
    if "=" not in text or "." not in text.split("=", 1)[0]:
        raise ScenarioError(f"--set {text!r}: expected node.param=value")
    key, raw = text.split("=", 1)
    node, param = key.split(".", 1)
    if not node or not param:
        raise ScenarioError(f"--set {text!r}: expected node.param=value")
    try:
        value = yaml.safe_load(raw) if raw != "" else ""
    except yaml.YAMLError:
        value = raw
    if isinstance(value, dict) or (isinstance(value, list) and any(isinstance(v, (dict, list)) for v in value)):
        # A JSON-valued parameter (desired_shape, regions) given bare: its JSON text, as the
        # parameter takes it, not the "bool, int, float, string or list" refusal.
        value = json.dumps(value)
    return node, param, _param_value(value, f"--set {key}")


def apply_overrides(scenario: Scenario, overrides: list[str], duration_s: float | None = None) -> Scenario:
    nodes = list(scenario.nodes)
    for text in overrides:
        node, param, value = parse_override(text)
        scenario.node(node)  # a clear error when no node has that name
        # By label (one node) or by name (every node of that name, e.g. one per finger).
        for idx, n in enumerate(nodes):
            if node in (n.label, n.name):
                nodes[idx] = replace(n, parameters={**n.parameters, param: value})
    end = scenario.end
    if duration_s is not None:
        end = replace(end, duration_s=_positive(duration_s, "--duration"))
    return replace(scenario, nodes=tuple(nodes), end=end)


def shape_override(scenario: Scenario, shape_json: str) -> Scenario:
    """Set the desired shape of every shape_planner (validated now, before anything starts)."""
    from pliant_core.shape.curves import curve_from_config

    try:
        spec = json.loads(shape_json)
    except json.JSONDecodeError as exc:
        raise ScenarioError(f"--shape is not valid JSON: {exc}") from None
    curve_from_config(spec)
    planners = [n for n in scenario.nodes if n.executable == "shape_planner"]
    if not planners:
        raise ScenarioError(f"--shape: scenario {scenario.name!r} has no shape_planner")
    nodes = tuple(replace(n, parameters={**n.parameters, "desired_shape": json.dumps(spec)})
                  if n.executable == "shape_planner" else n for n in scenario.nodes)
    return replace(scenario, nodes=nodes)


def describe(scenario: Scenario) -> str:
    end = scenario.end
    parts = []
    if end.duration_s is not None:
        parts.append(f"{end.duration_s:g} s {end.clock}")
    if end.on_complete:
        parts.append("until " + ", ".join(end.on_complete) + " complete")
    procs = scenario.processes()
    where = f" in {len(procs)} processes" if len(procs) != len(scenario.nodes) else ""
    return f"{len(scenario.nodes)} nodes{where}, ends {' or '.join(parts)}"
