"""The interface contract of the Pliant graph: every topic and service, in one YAML file.

Nodes, the orchestrator, the recorder and the README's topics table all read
``msg_definitions/contract.yaml`` through this module, so a topic name or QoS is written in
exactly one place. Entries are referred to by a stable ``id``; the ROS ``name`` may be
relative (resolved in the node's namespace) or absolute.
"""

from __future__ import annotations

import math
import os
import re
import sys
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any, TypeVar

import yaml

from pliant_core.errors import ContractError

RELIABILITIES = ("reliable", "best_effort")
DURABILITIES = ("volatile", "transient_local")
ANY_NODE = "*"
def same_run(stamped: str, own: str) -> bool:
    """Whether a metrics/status message stamped with run id ``stamped`` counts for run ``own``.

    It does for the same run, or when either side stamps none (a lab's driver that is no
    PliantNode).
    """
    return not stamped or not own or stamped == own


# The parameter text of every device node's ``commanders`` (who may command it).
# While another node publishes on its command topic every command is refused and the device
# holds still (a stranger's messages cannot be told from the commander's): the README's
# "Faults and bad input" says so, the one-clause text here is what ``ros2 param describe`` shows.
COMMANDERS_TEXT = ("nodes allowed to command: comma-separated fully qualified names or fnmatch patterns, e.g. "
                   "/finger_*/finger_controller (\"\" = any)")

_TYPE_RE = re.compile(r"^[a-z][a-z0-9_]*/(msg|srv)/[A-Z][A-Za-z0-9]*$")
_NAME_RE = re.compile(r"^/?[A-Za-z_~][A-Za-z0-9_]*(/[A-Za-z_][A-Za-z0-9_]*)*$")
_ID_RE = re.compile(r"^[a-z][a-z0-9_]*$")

_TOPIC_KEYS = {
    "id", "name", "type", "qos", "units", "frame", "rate_hz", "publishers", "subscribers",
    "description",
}
_SERVICE_KEYS = {"id", "name", "type", "servers", "clients", "description"}


@dataclass(frozen=True)
class QosSpec:
    """Quality of service of a topic (history is always keep-last ``depth``)."""

    reliability: str
    durability: str
    depth: int

    def __post_init__(self) -> None:
        if self.reliability not in RELIABILITIES:
            raise ContractError(f"qos.reliability {self.reliability!r} not in {RELIABILITIES}")
        if self.durability not in DURABILITIES:
            raise ContractError(f"qos.durability {self.durability!r} not in {DURABILITIES}")
        if isinstance(self.depth, bool) or not isinstance(self.depth, int) or self.depth < 1:
            raise ContractError(f"qos.depth must be an integer >= 1, got {self.depth!r}")


@dataclass(frozen=True)
class TopicSpec:
    """One topic of the graph. ``rate_hz`` 0 means published on events, not periodically."""

    id: str
    name: str
    type: str
    qos: QosSpec
    units: str
    frame: str
    rate_hz: float
    publishers: tuple[str, ...]
    subscribers: tuple[str, ...]
    description: str = ""

    @property
    def package(self) -> str:
        """The message type's package, e.g. ``geometry_msgs``."""
        return self.type.split("/")[0]

    @property
    def type_name(self) -> str:
        """The message type's own name, e.g. ``PoseArray``."""
        return self.type.split("/")[-1]


@dataclass(frozen=True)
class ServiceSpec:
    """One service of the graph."""

    id: str
    name: str
    type: str
    servers: tuple[str, ...]
    clients: tuple[str, ...]
    description: str = ""


@dataclass(frozen=True)
class Contract:
    """The loaded, validated contract."""

    version: int
    nodes: Mapping[str, str]
    topics: Mapping[str, TopicSpec]
    services: Mapping[str, ServiceSpec]
    path: Path | None = None

    def topic(self, topic_id: str) -> TopicSpec:
        """The topic with id ``topic_id`` (ContractError naming the known ones)."""
        try:
            return self.topics[topic_id]
        except KeyError:
            raise ContractError(
                f"no topic with id {topic_id!r} in the contract; known ids: "
                f"{', '.join(sorted(self.topics))}"
            ) from None

    def service(self, service_id: str) -> ServiceSpec:
        """The service with id ``service_id`` (ContractError naming the known ones)."""
        try:
            return self.services[service_id]
        except KeyError:
            raise ContractError(
                f"no service with id {service_id!r} in the contract; known ids: "
                f"{', '.join(sorted(self.services))}"
            ) from None

    def topic_by_name(self, name: str) -> TopicSpec | None:
        """The topic whose ROS name is ``name`` (relative names match their last part)."""
        return _by_name(self.topics.values(), name)

    def service_by_name(self, name: str) -> ServiceSpec | None:
        """The service whose ROS name is ``name`` (relative names match their last part)."""
        return _by_name(self.services.values(), name)

    def published_by(self, node: str) -> list[TopicSpec]:
        """The topics contract node ``node`` publishes (any node's included)."""
        return [t for t in self.topics.values() if node in t.publishers or ANY_NODE in t.publishers]

    def subscribed_by(self, node: str) -> list[TopicSpec]:
        """The topics contract node ``node`` subscribes to."""
        return [t for t in self.topics.values() if node in t.subscribers]


_Spec = TypeVar("_Spec", TopicSpec, ServiceSpec)


def _by_name(specs: Iterable[_Spec], name: str) -> _Spec | None:
    specs = list(specs)
    for spec in specs:
        if spec.name.lstrip("/") == name.lstrip("/"):
            return spec
    for spec in specs:
        if not spec.name.startswith("/") and name.endswith("/" + spec.name):
            return spec
    return None


def _require(entry: Mapping[str, Any], key: str, where: str) -> Any:
    if key not in entry:
        raise ContractError(f"{where}: missing required field {key!r}")
    return entry[key]


def _str(entry: Mapping[str, Any], key: str, where: str, default: str | None = None) -> str:
    value = entry.get(key, default) if default is not None else _require(entry, key, where)
    if not isinstance(value, str):
        raise ContractError(f"{where}: field {key!r} must be a string, got {value!r}")
    return value


def _names(entry: Mapping[str, Any], key: str, where: str, nodes: Mapping[str, str]) -> tuple[str, ...]:
    value = entry.get(key, [])
    if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
        raise ContractError(f"{where}: field {key!r} must be a list of node names")
    for v in value:
        if v != ANY_NODE and v not in nodes:
            raise ContractError(
                f"{where}: {key} names unknown node {v!r}; declare it under 'nodes' "
                f"(known: {', '.join(sorted(nodes))})"
            )
    return tuple(value)


def _check_common(entry: Mapping[str, Any], where: str, allowed: set[str], kind: str) -> tuple[str, str, str]:
    if not isinstance(entry, Mapping):
        raise ContractError(f"{where}: each entry must be a mapping, got {entry!r}")
    unknown = set(entry) - allowed
    if unknown:
        raise ContractError(f"{where}: unknown field(s) {sorted(unknown)}; allowed: {sorted(allowed)}")
    ident = _str(entry, "id", where)
    where = f"{where} ({ident})"
    if not _ID_RE.match(ident):
        raise ContractError(f"{where}: id must be snake_case [a-z][a-z0-9_]*")
    name = _str(entry, "name", where)
    if not _NAME_RE.match(name) or "//" in name:
        raise ContractError(f"{where}: {name!r} is not a valid ROS name")
    type_ = _str(entry, "type", where)
    if not _TYPE_RE.match(type_) or type_.split("/")[1] != kind:
        raise ContractError(f"{where}: type {type_!r} must look like pkg/{kind}/Name")
    return ident, name, type_


def parse_contract(data: Any, path: Path | None = None) -> Contract:
    """Validate the contract's YAML structure; every error names the offending entry."""
    src = str(path) if path else "contract"
    if not isinstance(data, Mapping):
        raise ContractError(f"{src}: top level must be a mapping with version, nodes, topics, services")
    unknown = set(data) - {"version", "nodes", "topics", "services"}
    if unknown:
        raise ContractError(f"{src}: unknown top-level key(s) {sorted(unknown)}")
    version = data.get("version")
    if version != 1:
        raise ContractError(f"{src}: version must be 1, got {version!r}")
    nodes_raw = data.get("nodes", {})
    if not isinstance(nodes_raw, Mapping) or not all(
        isinstance(k, str) and isinstance(v, str) for k, v in nodes_raw.items()
    ):
        raise ContractError(f"{src}: 'nodes' must map node name -> description")
    nodes = dict(nodes_raw)

    topics: dict[str, TopicSpec] = {}
    names: dict[str, str] = {}
    for i, entry in enumerate(data.get("topics") or []):
        where = f"{src}: topics[{i}]"
        ident, name, type_ = _check_common(entry, where, _TOPIC_KEYS, "msg")
        where = f"{where} ({ident})"
        if ident in topics:
            raise ContractError(f"{where}: duplicate topic id")
        if name in names:
            raise ContractError(f"{where}: topic name {name!r} already used by {names[name]!r}")
        qos_raw = _require(entry, "qos", where)
        if not isinstance(qos_raw, Mapping) or set(qos_raw) != {"reliability", "durability", "depth"}:
            raise ContractError(f"{where}: qos must have exactly reliability, durability, depth")
        try:
            qos = QosSpec(**qos_raw)
        except ContractError as exc:
            raise ContractError(f"{where}: {exc}") from None
        rate = _require(entry, "rate_hz", where)
        if isinstance(rate, bool) or not isinstance(rate, (int, float)) or not math.isfinite(rate) or rate < 0:
            raise ContractError(f"{where}: rate_hz must be a finite number >= 0 (0 = on events), got {rate!r}")
        topics[ident] = TopicSpec(
            id=ident,
            name=name,
            type=type_,
            qos=qos,
            units=_str(entry, "units", where),
            frame=_str(entry, "frame", where, ""),
            rate_hz=float(rate),
            publishers=_names(entry, "publishers", where, nodes),
            subscribers=_names(entry, "subscribers", where, nodes),
            description=_str(entry, "description", where, ""),
        )
        names[name] = ident

    services: dict[str, ServiceSpec] = {}
    for i, entry in enumerate(data.get("services") or []):
        where = f"{src}: services[{i}]"
        ident, name, type_ = _check_common(entry, where, _SERVICE_KEYS, "srv")
        where = f"{where} ({ident})"
        if ident in services:
            raise ContractError(f"{where}: duplicate service id")
        services[ident] = ServiceSpec(
            id=ident,
            name=name,
            type=type_,
            servers=_names(entry, "servers", where, nodes),
            clients=_names(entry, "clients", where, nodes),
            description=_str(entry, "description", where, ""),
        )
    return Contract(version=1, nodes=nodes, topics=topics, services=services, path=path)


def default_contract_path() -> Path:
    """Where the contract is: $PLIANT_CONTRACT, the source tree, or a colcon/pip install."""
    env = os.environ.get("PLIANT_CONTRACT")
    if env:
        return Path(env)
    here = Path(__file__).resolve()
    for parent in here.parents:
        candidate = parent / "msg_definitions" / "contract.yaml"
        if candidate.is_file():
            return candidate
    for prefix in [sys.prefix, *os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep)]:
        if prefix:
            candidate = Path(prefix) / "share" / "pliant_core" / "msg_definitions" / "contract.yaml"
            if candidate.is_file():
                return candidate
    raise ContractError(
        "cannot find msg_definitions/contract.yaml: set PLIANT_CONTRACT to its path"
    )


def load_contract(path: str | os.PathLike[str] | None = None) -> Contract:
    """Load and validate the contract (the default one is cached)."""
    if path is None:
        return _load_default()
    return _load(Path(path))


@lru_cache(maxsize=1)
def _load_default() -> Contract:
    return _load(default_contract_path())


def _load(path: Path) -> Contract:
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ContractError(f"cannot read contract {path}: {exc.strerror}") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ContractError(f"{path}: malformed YAML: {exc}") from None
    return parse_contract(data, path)
