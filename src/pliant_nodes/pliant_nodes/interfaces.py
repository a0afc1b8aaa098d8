"""Contract → rclpy: QoS profiles, message classes, publishers and subscriptions by id."""

from __future__ import annotations

import importlib
from collections.abc import Callable
from typing import Any

from rclpy.client import Client
from rclpy.node import Node
from rclpy.publisher import Publisher
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.service import Service
from rclpy.subscription import Subscription

from pliant_core.contract import Contract, QosSpec, TopicSpec, load_contract

_RELIABILITY = {"reliable": ReliabilityPolicy.RELIABLE, "best_effort": ReliabilityPolicy.BEST_EFFORT}
_DURABILITY = {"volatile": DurabilityPolicy.VOLATILE, "transient_local": DurabilityPolicy.TRANSIENT_LOCAL}


def qos_profile(spec: QosSpec) -> QoSProfile:
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=spec.depth,
        reliability=_RELIABILITY[spec.reliability],
        durability=_DURABILITY[spec.durability],
    )


def message_class(type_name: str) -> Any:
    """``geometry_msgs/msg/PoseArray`` (or ``geometry_msgs/PoseArray``) → the generated Python class."""
    parts = type_name.split("/")
    pkg, kind, name = (parts[0], "msg", parts[1]) if len(parts) == 2 else parts
    module = importlib.import_module(f"{pkg}.{kind}")
    return getattr(module, name)


def contract() -> Contract:
    return load_contract()


def topic(topic_id: str) -> TopicSpec:
    return load_contract().topic(topic_id)


def contract_frame(topic_id: str) -> str | None:
    """The frame the contract fixes for a topic's ``header.frame_id`` (``world``), or None
    where it fixes none (empty, or set by a parameter)."""
    frame = topic(topic_id).frame.strip()
    return frame if frame.isidentifier() else None


def publisher(node: Node, topic_id: str) -> Publisher:
    spec = topic(topic_id)
    return node.create_publisher(message_class(spec.type), spec.name, qos_profile(spec.qos))


def subscription(node: Node, topic_id: str, callback: Callable[[Any], None], *, raw: bool = False,
                 namespace: str | None = None, latest_only: bool = False, volatile: bool = False,
                 **kwargs: Any) -> Subscription:
    """``namespace``: read a relative topic in another namespace (e.g. another node's port).
    ``latest_only``: keep only the newest sample (history depth 1) — a controller answering
    states never works through a backlog of old ones after a stall; the rest of the contract's
    QoS is kept. ``volatile``: ask a transient-local topic for no history — for a node that
    needs only what comes from now on (a late or respawned one would first work through the
    publisher's kept samples)."""
    spec = topic(topic_id)
    name = spec.name
    if namespace is not None and not name.startswith("/"):
        name = f"{namespace.rstrip('/')}/{name}"
    qos = qos_profile(spec.qos)
    if latest_only:
        qos.depth = 1
    if volatile:
        qos.durability = DurabilityPolicy.VOLATILE
    return node.create_subscription(message_class(spec.type), name, callback, qos, raw=raw, **kwargs)


def service(node: Node, service_id: str, callback: Callable[[Any, Any], Any]) -> Service:
    spec = load_contract().service(service_id)
    return node.create_service(message_class(spec.type), spec.name, callback)


def client(node: Node, service_id: str) -> Client:
    spec = load_contract().service(service_id)
    return node.create_client(message_class(spec.type), spec.name)
