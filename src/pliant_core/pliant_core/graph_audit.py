"""The running graph checked against the contract.

No ROS here: the orchestrator gathers the endpoints, this module judges them.

An :class:`Endpoint` is one publisher, subscription or service server as the ROS graph
reports it, with the names its node may be listed under in the contract (the scenario's node
name and its executable). :func:`audit` says, one sentence each, what contradicts the
contract: a topic or service the contract does not know, another type, a node the contract
does not list for that role, a publisher's reliability or durability other than the
contract's, or a subscription that asks for more than the contract's publishers offer (it
would never match). Depth is not compared: DDS discovery does not carry it.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

from pliant_core.contract import ANY_NODE, Contract, ServiceSpec, TopicSpec
from pliant_core.errors import ContractError

KINDS = ("publisher", "subscription", "server")
#: Topics and services every rclpy node has; not part of the contract.
INFRASTRUCTURE_TOPICS = ("/rosout", "/parameter_events")
INFRASTRUCTURE_SERVICES = ("describe_parameters", "get_parameter_types", "get_parameters", "list_parameters",
                           "set_parameters", "set_parameters_atomically", "get_type_description")


@dataclass(frozen=True)
class Endpoint:
    """One publisher, subscription or service server of the running graph."""

    kind: str                  # one of KINDS
    name: str                  # fully resolved ROS name
    type: str                  # pkg/msg/Name or pkg/srv/Name
    node: str                  # the node's fully qualified name
    aliases: tuple[str, ...]   # names the contract may list the node under
    reliability: str | None = None   # "reliable" | "best_effort" (topics)
    durability: str | None = None    # "volatile" | "transient_local" (topics)

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ContractError(f"Endpoint.kind {self.kind!r} not in {KINDS}")


def _listed(names: tuple[str, ...], aliases: tuple[str, ...]) -> bool:
    return ANY_NODE in names or any(a in names for a in aliases)


def _topic_problems(e: Endpoint, spec: TopicSpec) -> list[str]:
    out = []
    who = f"{e.node} {'publishes' if e.kind == 'publisher' else 'subscribes to'} {e.name}"
    if e.type != spec.type:
        out.append(f"{who} as {e.type}; the contract's {spec.id} is {spec.type}")
    listed = spec.publishers if e.kind == "publisher" else spec.subscribers
    if not _listed(listed, e.aliases):
        out.append(f"{who}; the contract lists as its {e.kind}s only {', '.join(listed) or 'none'}")
    q = spec.qos
    if e.kind == "publisher":
        for field, got, want in (("reliability", e.reliability, q.reliability),
                                 ("durability", e.durability, q.durability)):
            if got is not None and got != want:
                out.append(f"{who} with {field} {got}; the contract says {want}")
    else:  # a request above the offer never matches
        if e.reliability == "reliable" and q.reliability == "best_effort":
            out.append(f"{who} asking for reliable delivery; the contract's publishers offer best_effort")
        if e.durability == "transient_local" and q.durability == "volatile":
            out.append(f"{who} asking for transient_local; the contract's publishers offer volatile")
    return out


def _service_problems(e: Endpoint, spec: ServiceSpec) -> list[str]:
    out = []
    if e.type != spec.type:
        out.append(f"{e.node} serves {e.name} as {e.type}; the contract's {spec.id} is {spec.type}")
    if not _listed(spec.servers, e.aliases):
        out.append(f"{e.node} serves {e.name}; the contract lists as its servers only "
                   f"{', '.join(spec.servers) or 'none'}")
    return out


def audit(contract: Contract, endpoints: Iterable[Endpoint]) -> list[str]:
    """Every contradiction between ``endpoints`` and ``contract``, sorted, without repeats."""
    problems: set[str] = set()
    for e in endpoints:
        if e.kind == "server":
            if e.name.rsplit("/", 1)[-1] in INFRASTRUCTURE_SERVICES:
                continue
            service = contract.service_by_name(e.name)
            if service is None:
                problems.add(f"{e.node} serves {e.name} ({e.type}), which the contract does not list")
            else:
                problems.update(_service_problems(e, service))
            continue
        if e.name in INFRASTRUCTURE_TOPICS:
            continue
        topic = contract.topic_by_name(e.name)
        if topic is None:
            verb = "publishes" if e.kind == "publisher" else "subscribes to"
            problems.add(f"{e.node} {verb} {e.name} ({e.type}), which the contract does not list")
        else:
            problems.update(_topic_problems(e, topic))
    return sorted(problems)
