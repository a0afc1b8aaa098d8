"""``scripts/pliant topic|node|param …``: a live graph looked at without the ros2 CLI (which
PyPI does not carry). Output is shaped like ``ros2 topic …``, ``ros2 node …`` and
``ros2 param …``. Each command is one short-lived rclpy node (hidden: its name starts with
``_``) on the chosen domain, which waits ``--spin-time`` seconds for discovery first.
"""

from __future__ import annotations

import argparse
import itertools
import math
import os
import statistics
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

import yaml

from pliant_core.errors import PliantError


class Live:
    """The command's node (its graph queries pass through) and ``spin(seconds)``."""

    def __init__(self, node: Any, executor: Any) -> None:
        self.node = node
        self.executor = executor

    def spin(self, seconds: float) -> None:
        _spin(self.executor, seconds)

    def __getattr__(self, name: str) -> Any:
        return getattr(self.node, name)


@contextmanager
def graph_node(domain_id: int, spin_time: float) -> Iterator[Live]:
    """An rclpy node on ``domain_id`` with its own executor, after ``spin_time`` s of discovery."""
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor

    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain_id, args=[])
    node = rclpy.create_node(f"_pliant_cli_{os.getpid()}", context=ctx, enable_rosout=False,
                             start_parameter_services=False)
    executor = SingleThreadedExecutor(context=ctx)
    executor.add_node(node)
    try:
        _spin(executor, spin_time)
        yield Live(node, executor)
    finally:
        executor.shutdown(timeout_sec=1.0)
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)


def _spin(executor: Any, seconds: float, until: Callable[[], bool] | None = None) -> None:
    end = time.monotonic() + seconds
    while time.monotonic() < end and not (until and until()):
        executor.spin_once(timeout_sec=min(0.05, max(end - time.monotonic(), 0.0)))


def _fqn(name: str, ns: str) -> str:
    return f"{ns.rstrip('/')}/{name}"


def _visible(name: str, show_hidden: bool) -> bool:
    return show_hidden or not any(part.startswith("_") for part in name.split("/") if part)


def _topic_types(node: Any, topic: str) -> list[str]:
    return dict(node.get_topic_names_and_types()).get(topic, [])


def _need_type(node: Any, topic: str, wait_s: float = 5.0) -> str:
    """The topic's type, waiting up to ``wait_s`` for discovery to bring it (it took more than
    1.5 s with the graph's run keeping both cores of a 2-core VM busy)."""
    end = time.monotonic() + wait_s
    types = _topic_types(node, topic)
    while not types and time.monotonic() < end:
        node.spin(0.1)
        types = _topic_types(node, topic)
    if not types:
        raise PliantError(f"topic {topic} is not in the graph on this domain (no publisher or subscriber seen; "
                          f"is the run up, and on this --domain-id?)")
    return str(types[0])


# topic -----------------------------------------------------------------------------------------

def settled(node: Any, snapshot: Callable[[], Any], extra_s: float = 5.0) -> Any:
    """``snapshot()`` once discovery has stopped adding to it for 0.5 s (at most ``extra_s``
    beyond the spin already done): under load a fresh participant learns a graph's endpoints
    over several seconds."""
    end = time.monotonic() + extra_s
    last = snapshot()
    while time.monotonic() < end:
        node.spin(0.5)
        now = snapshot()
        if now == last:
            return now
        last = now
    return last


def topic_list(node: Any, show_types: bool, show_hidden: bool) -> str:
    found = settled(node, lambda: sorted((n, tuple(t)) for n, t in node.get_topic_names_and_types()))
    rows = [(n, t) for n, t in found if _visible(n, show_hidden)]
    return "\n".join(f"{n} [{', '.join(t)}]" if show_types else n for n, t in rows)


def _qos_lines(q: Any) -> list[str]:
    def enum(v: Any) -> str:
        return str(getattr(v, "name", v)).upper()

    return [f"  Reliability: {enum(q.reliability)}", f"  History (Depth): {enum(q.history)} ({q.depth})",
            f"  Durability: {enum(q.durability)}", f"  Lifespan: {q.lifespan.nanoseconds} nanoseconds",
            f"  Deadline: {q.deadline.nanoseconds} nanoseconds", f"  Liveliness: {enum(q.liveliness)}"]


UNKNOWN_NODE = "_NODE_NAME_UNKNOWN_"  # what rmw reports for an endpoint before its node's discovery data


def topic_info(node: Any, topic: str, verbose: bool) -> str:
    msgtype = _need_type(node, topic)
    pubs, subs = node.get_publishers_info_by_topic(topic), node.get_subscriptions_info_by_topic(topic)
    end = time.monotonic() + 5.0  # (seen under load: endpoints first, their node names later)
    while verbose and any(i.node_name == UNKNOWN_NODE for i in pubs + subs) and time.monotonic() < end:
        node.spin(0.1)
        pubs, subs = node.get_publishers_info_by_topic(topic), node.get_subscriptions_info_by_topic(topic)
    out = [f"Type: {msgtype}", "", f"Publisher count: {len(pubs)}"]
    if verbose:
        out += _endpoints(pubs, "PUBLISHER")
    out += ["", f"Subscription count: {len(subs)}"]
    if verbose:
        out += _endpoints(subs, "SUBSCRIPTION")
    return "\n".join(out)


def _endpoints(infos: list[Any], kind: str) -> list[str]:
    out = []
    for i in infos:
        out += ["", f"Node name: {i.node_name}", f"Node namespace: {i.node_namespace}", f"Topic type: {i.topic_type}",
                f"Endpoint type: {kind}", "QoS profile:", *_qos_lines(i.qos_profile)]
    return out


def _field(value: Any, path: str, topic: str) -> Any:
    for part in path.split("."):
        fields = getattr(value, "get_fields_and_field_types", None)
        if fields is None or part not in fields():
            have = ", ".join(fields()) if fields else "none (a value)"
            raise PliantError(f"--field {path}: {topic} has no field {part!r} there (fields: {have})")
        value = getattr(value, part)
    return value


def to_yaml(value: Any) -> str:
    from pliant_nodes.conversions import to_plain

    plain = to_plain(value)

    def clean(v: Any) -> Any:  # NaN / inf as YAML has them; bytes as lists of numbers
        if isinstance(v, dict):
            return {k: clean(x) for k, x in v.items()}
        if isinstance(v, list):
            return [clean(x) for x in v]
        if isinstance(v, bytes):
            return list(v)
        return v

    text = yaml.safe_dump(clean(plain), sort_keys=False, default_flow_style=False, allow_unicode=True, width=1000)
    return text.removesuffix("...\n")


def topic_echo(node: Any, topic: str, *, once: bool, field: str | None, count: int, timeout: float,
               out: Callable[[str], None]) -> int:
    """Print messages as YAML, each followed by ``---``; returns how many were printed."""
    from pliant_bag.qos import for_subscription
    from pliant_nodes.interfaces import message_class

    deadline = time.monotonic() + timeout
    msgtype = _need_type(node, topic, wait_s=timeout)  # the publisher may come up after the command starts
    offered = [i.qos_profile for i in node.get_publishers_info_by_topic(topic)]
    got: list[int] = [0]
    limit = 1 if once else count

    def cb(msg: Any) -> None:
        if limit and got[0] >= limit:
            return
        value = _field(msg, field, topic) if field else msg
        text = to_yaml(value) if hasattr(value, "get_fields_and_field_types") or isinstance(value, (list, tuple)) \
            else f"{value}\n"
        out(text + "---")
        got[0] += 1

    node.create_subscription(message_class(msgtype), topic, cb, for_subscription(offered, 10))
    while (not limit or got[0] < limit) and time.monotonic() < deadline:
        node.spin(0.1)
    return got[0]


def hz_stats(arrivals: list[float]) -> tuple[float, float, float, float] | None:
    """(average rate Hz, min, max, std dev of the intervals s) of arrival times, or None."""
    if len(arrivals) < 2:
        return None
    d = [b - a for a, b in itertools.pairwise(arrivals)]
    mean = sum(d) / len(d)
    return (1.0 / mean if mean > 0 else math.inf), min(d), max(d), statistics.pstdev(d)


def topic_hz(node: Any, topic: str, *, window: int, duration: float, out: Callable[[str], None]) -> list[float]:
    """Print the rate once a second over the last ``window`` messages for ``duration`` s;
    returns the rates printed."""
    from pliant_bag.qos import for_subscription
    from pliant_nodes.interfaces import message_class

    msgtype = _need_type(node, topic)
    offered = [i.qos_profile for i in node.get_publishers_info_by_topic(topic)]
    arrivals: list[float] = []

    def cb(_raw: bytes) -> None:
        arrivals.append(time.monotonic())
        del arrivals[:-window - 1]

    node.create_subscription(message_class(msgtype), topic, cb, for_subscription(offered, 100), raw=True)
    rates: list[float] = []
    end = time.monotonic() + duration
    while time.monotonic() < end:
        node.spin(min(1.0, max(end - time.monotonic(), 0.0)))
        stats = hz_stats(arrivals)
        if stats is None:
            out("no new messages")
            continue
        rate, lo, hi, sd = stats
        rates.append(rate)
        out(f"average rate: {rate:.3f}\n\tmin: {lo:.3f}s max: {hi:.3f}s std dev: {sd:.5f}s window: "
            f"{len(arrivals) - 1}")
    return rates


# node ------------------------------------------------------------------------------------------

def node_list(node: Any, show_hidden: bool) -> str:
    names = settled(node, lambda: sorted({_fqn(n, ns) for n, ns in node.get_node_names_and_namespaces()}))
    return "\n".join(n for n in names if _visible(n, show_hidden))


def _split_fqn(fqn: str) -> tuple[str, str]:
    ns, _, name = fqn.rpartition("/")
    return name, ns or "/"


def node_info(node: Any, fqn: str) -> str:
    name, ns = _split_fqn(fqn)
    end = time.monotonic() + 5.0
    while (name, ns) not in set(node.get_node_names_and_namespaces()) and time.monotonic() < end:
        node.spin(0.1)
    if (name, ns) not in set(node.get_node_names_and_namespaces()):
        raise PliantError(f"node {fqn} is not in the graph on this domain; `scripts/pliant node list` shows those "
                          f"that are")

    def block(title: str, rows: list[tuple[str, list[str]]]) -> list[str]:
        return [f"  {title}:"] + [f"    {n}: {', '.join(t)}" for n, t in sorted(rows)]

    return "\n".join([fqn,
                      *block("Subscribers", node.get_subscriber_names_and_types_by_node(name, ns)),
                      *block("Publishers", node.get_publisher_names_and_types_by_node(name, ns)),
                      *block("Service Servers", node.get_service_names_and_types_by_node(name, ns)),
                      *block("Service Clients", node.get_client_names_and_types_by_node(name, ns))])


# param -----------------------------------------------------------------------------------------

TYPE_NAMES = {1: "boolean", 2: "integer", 3: "double", 4: "string", 5: "byte array", 6: "boolean array",
              7: "integer array", 8: "double array", 9: "string array"}


def _client(node: Any, fqn: str, timeout: float) -> Any:
    from rclpy.parameter_client import AsyncParameterClient

    client = AsyncParameterClient(node, fqn)
    end = time.monotonic() + timeout
    while not client.services_are_ready():
        if time.monotonic() > end:
            raise PliantError(f"node {fqn} offers no parameter services on this domain within {timeout:g} s (is it "
                              f"running? `scripts/pliant node list`)")
        node.spin(0.1)
    return client


def _wait(node: Any, send: Any, timeout: float, what: str) -> Any:
    """The answer to the request ``send()`` sends, sent again while none comes (a node that
    has not matched this fresh client yet drops its answer; get, list, describe and setting
    one value are all idempotent): :func:`pliant_orchestrator.monitor.first_answer`."""
    from pliant_orchestrator.monitor import first_answer

    result, sent = first_answer(send, node.spin, timeout)
    if result is None:
        raise PliantError(f"{what}: no answer within {timeout:g} s ({sent} requests sent)")
    return result


def _value(pv: Any) -> Any:
    from rclpy.parameter import parameter_value_to_python

    return parameter_value_to_python(pv)


def param_list(node: Any, fqn: str, timeout: float) -> str:
    client = _client(node, fqn, timeout)
    names = sorted(_wait(node, lambda: client.list_parameters(), timeout, f"{fqn} list").result.names)
    return f"{fqn}:\n" + "\n".join(f"  {n}" for n in names)


def param_get(node: Any, fqn: str, name: str, timeout: float) -> str:
    client = _client(node, fqn, timeout)
    values = _wait(node, lambda: client.get_parameters([name]), timeout, f"{fqn} get").values
    if not values or values[0].type == 0:
        raise PliantError(f"{fqn} has no parameter {name!r} (`scripts/pliant param list {fqn}`)")
    kind = TYPE_NAMES.get(values[0].type, "unknown").capitalize()
    return f"{kind} value is: {_value(values[0])}"


def param_set(node: Any, fqn: str, name: str, text: str, timeout: float) -> tuple[bool, str]:
    """Set ``name`` (the value as YAML, as ``ros2 param set`` takes it); (ok, what to print)."""
    from rclpy.parameter import Parameter

    value = yaml.safe_load(text)
    client = _client(node, fqn, timeout)
    if isinstance(value, int) and not isinstance(value, bool):
        # a double parameter given "30" is meant as 30.0: follow the parameter's declared type
        current = _wait(node, lambda: client.get_parameters([name]), timeout, f"{fqn} get").values
        if current and current[0].type == 3:
            value = float(value)
    wanted = [Parameter(name, value=value)]
    result = _wait(node, lambda: client.set_parameters(wanted), timeout, f"{fqn} set").results[0]
    if result.successful:
        return True, "Set parameter successful"
    return False, f"Setting parameter failed: {result.reason or 'refused (no reason given)'}"


def param_describe(node: Any, fqn: str, name: str, timeout: float) -> str:
    client = _client(node, fqn, timeout)
    descs = _wait(node, lambda: client.describe_parameters([name]), timeout, f"{fqn} describe").descriptors
    if not descs or descs[0].type == 0:
        raise PliantError(f"{fqn} has no parameter {name!r} (`scripts/pliant param list {fqn}`)")
    d = descs[0]
    out = [f"Parameter name: {d.name}", f"  Type: {TYPE_NAMES.get(d.type, 'unknown')}"]
    if d.description:
        out.append(f"  Description: {d.description}")
    out.append("  Constraints:")
    if d.read_only:
        out.append("    Read only: true")
    if d.dynamic_typing:
        out.append("    Dynamic typing: true")
    for r in d.floating_point_range:
        out += [f"    Min value: {r.from_value}", f"    Max value: {r.to_value}"]
    for r in d.integer_range:
        out += [f"    Min value: {r.from_value}", f"    Max value: {r.to_value}", f"    Step: {r.step}"]
    if d.additional_constraints:
        out.append(f"    {d.additional_constraints}")
    return "\n".join(out)


# CLI -------------------------------------------------------------------------------------------

def _domain(args: argparse.Namespace) -> int:
    from pliant_orchestrator.cli import _domain as parse_domain  # one parser of --domain-id for every command

    return parse_domain(args.domain_id)


def _say(text: str) -> None:
    sys.stdout.write(text + "\n")
    sys.stdout.flush()


def cmd_topic(args: argparse.Namespace) -> int:
    with graph_node(_domain(args), args.spin_time) as node:
        if args.verb == "list":
            _say(topic_list(node, args.show_types, args.include_hidden))
        elif args.verb == "info":
            _say(topic_info(node, args.topic, args.verbose))
        elif args.verb == "echo":
            n = topic_echo(node, args.topic, once=args.once, field=args.field, count=args.count,
                           timeout=args.timeout, out=_say)
            if n == 0:
                print(f"no message on {args.topic} within {args.timeout:g} s", file=sys.stderr)
                return 1
        else:
            rates = topic_hz(node, args.topic, window=args.window, duration=args.duration, out=_say)
            return 0 if rates else 1
    return 0


def cmd_node(args: argparse.Namespace) -> int:
    with graph_node(_domain(args), args.spin_time) as node:
        _say(node_list(node, args.all) if args.verb == "list" else node_info(node, args.node))
    return 0


def cmd_param(args: argparse.Namespace) -> int:
    with graph_node(_domain(args), args.spin_time) as node:
        if args.verb == "list":
            _say(param_list(node, args.node, args.timeout))
        elif args.verb == "get":
            _say(param_get(node, args.node, args.name, args.timeout))
        elif args.verb == "describe":
            _say(param_describe(node, args.node, args.name, args.timeout))
        else:
            ok, text = param_set(node, args.node, args.name, args.value, args.timeout)
            _say(text)
            return 0 if ok else 1
    return 0


def add_parsers(sub: Any) -> None:
    def common(p: argparse.ArgumentParser) -> None:
        p.add_argument("--domain-id", help="ROS_DOMAIN_ID of the graph (default: from the environment, else 0)")
        p.add_argument("--spin-time", type=float, default=2.0, metavar="S",
                       help="seconds to wait for discovery first (default 2; then lists wait until the graph "
                            "stops growing for 0.5 s, and a named topic or node is waited for, up to 5 s more)")

    t = sub.add_parser("topic", help="list, inspect, echo and time the topics of a live graph (like ros2 topic)")
    ts = t.add_subparsers(dest="verb", required=True)
    p = ts.add_parser("list", help="topic names")
    p.add_argument("-t", "--show-types", action="store_true")
    p.add_argument("--include-hidden", action="store_true", help="also topics under a name starting with _")
    p = ts.add_parser("info", help="type, publisher and subscription counts")
    p.add_argument("topic")
    p.add_argument("-v", "--verbose", action="store_true", help="each endpoint with its node and QoS")
    p = ts.add_parser("echo", help="print messages as YAML")
    p.add_argument("topic")
    p.add_argument("--once", action="store_true", help="print one message and exit")
    p.add_argument("--field", metavar="A.B", help="print only this field of each message")
    p.add_argument("--count", type=int, default=0, metavar="N", help="exit after N messages (0 = until --timeout)")
    p.add_argument("--timeout", type=float, default=30.0, metavar="S", help="give up after S seconds (default 30)")
    p = ts.add_parser("hz", help="message rate with min / max / std dev of the intervals")
    p.add_argument("topic")
    p.add_argument("--window", type=int, default=100, metavar="N", help="over the last N intervals (default 100)")
    p.add_argument("--duration", type=float, default=5.0, metavar="S", help="print once a second for S s (default 5)")
    for p in ts.choices.values():
        common(p)
    t.set_defaults(func=cmd_topic)

    n = sub.add_parser("node", help="list the nodes of a live graph and what each one opens (like ros2 node)")
    ns = n.add_subparsers(dest="verb", required=True)
    p = ns.add_parser("list", help="node names")
    p.add_argument("-a", "--all", action="store_true", help="also hidden nodes (a name starting with _)")
    p = ns.add_parser("info", help="a node's subscribers, publishers, service servers and clients")
    p.add_argument("node", help="fully qualified name, e.g. /finger_controller")
    for p in ns.choices.values():
        common(p)
    n.set_defaults(func=cmd_node)

    q = sub.add_parser("param", help="list, get, set and describe a live node's parameters (like ros2 param)")
    qs = q.add_subparsers(dest="verb", required=True)
    for verb, helptext in (("list", "parameter names"), ("get", "a parameter's value"),
                           ("set", "set a parameter (only those a node marks live take effect; the others are "
                                   "refused with the reason)"), ("describe", "type, description and constraints")):
        p = qs.add_parser(verb, help=helptext)
        p.add_argument("node", help="fully qualified name, e.g. /finger_controller")
        if verb != "list":
            p.add_argument("name")
        if verb == "set":
            p.add_argument("value", help="the value as YAML (30, 0.5, true, '[1, 2]', text)")
        p.add_argument("--timeout", type=float, default=10.0, metavar="S",
                       help="wait this long for the node's parameter services (default 10)")
        common(p)
    q.set_defaults(func=cmd_param)
