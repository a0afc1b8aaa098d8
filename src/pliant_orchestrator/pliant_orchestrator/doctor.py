"""``pliant doctor``: what ROS 2 is in use, and whether two processes can talk."""

from __future__ import annotations

import os
import threading
import time
from importlib import metadata
from pathlib import Path
from typing import Any

from pliant_orchestrator.launcher import ManagedProcess, child_env, stop_all
from pliant_orchestrator.scenario import NodeSpec


def _version(*dists: str) -> str:
    for d in dists:
        try:
            return f"{metadata.version(d)} ({d})"
        except metadata.PackageNotFoundError:
            continue
    return "unknown"


def doctor(domain_id: int, *, timeout_s: float = 15.0) -> int:
    import rclpy
    from rclpy.context import Context
    from rclpy.node import Node
    from rclpy.utilities import get_rmw_implementation_identifier
    from std_msgs.msg import Header

    from pliant_core.contract import load_contract
    from pliant_nodes.interfaces import qos_profile

    distro = os.environ.get("ROS_DISTRO")
    source = "apt install (sourced)" if os.environ.get("AMENT_PREFIX_PATH") and distro else "PyPI wheels"
    print(f"ROS distribution : {distro or 'jazzy'} ({source})")
    print(f"rclpy            : {_version('ros-rclpy', 'rclpy')}  at {Path(rclpy.__file__).parent}")
    print(f"RMW              : {os.environ.get('RMW_IMPLEMENTATION') or get_rmw_implementation_identifier()}")
    print(f"ROS_DOMAIN_ID    : {domain_id}")
    print(f"discovery        : {os.environ.get('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST (set by pliant)')}")

    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    spec = load_contract().topic("probe_heartbeat")
    got = threading.Event()
    first: list[float] = []
    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain_id, args=[])
    node = Node("pliant_doctor", context=ctx, enable_rosout=False)

    def on_msg(_msg: Header) -> None:
        if not first:
            first.append(time.monotonic())
        got.set()

    node.create_subscription(Header, "/doctor/" + spec.name, on_msg, qos_profile(spec.qos))
    log_dir = Path(os.environ.get("TMPDIR", "/tmp")) / f"pliant-doctor-{os.getpid()}"
    probe = ManagedProcess(
        spec=NodeSpec(name="pliant_probe", package="pliant_nodes", executable="pliant_probe",
                      namespace="/doctor", parameters={"rate_hz": 20.0}),
        log_path=log_dir / "probe.log",
        env=child_env(domain_id),
    )
    t0 = time.monotonic()
    probe.start()
    from rclpy.executors import SingleThreadedExecutor

    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    try:
        while not got.is_set() and time.monotonic() - t0 < timeout_s and probe.running:
            ex.spin_once(timeout_sec=0.05)
    finally:
        stop_all([probe], sigint_timeout_s=3.0, sigterm_timeout_s=3.0)
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)
    if got.is_set():
        print(f"loopback pub/sub : OK — first message from another process after {first[0] - t0:.2f} s")
        return 0
    print(f"loopback pub/sub : FAILED — no message from the probe process in {timeout_s:g} s.")
    print(f"  probe log: {probe.log_path}")
    print("  Check that no firewall blocks loopback UDP, that /dev/shm is writable, and that")
    print("  ROS_DOMAIN_ID is in 0–101; try another domain with --domain-id.")
    return 1


# Across hosts ----------------------------------------------------------------------------------
# `doctor --answer` on one host echoes the pings of `doctor --peers HOST` on another: a round
# trip through DDS between the two, over whatever discovery and transport the run would use.

def local_addresses() -> list[str]:
    """The IPv4 addresses of this host's interfaces (in its network namespace)."""
    import fcntl
    import socket
    import struct

    out = []
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        for _index, name in socket.if_nameindex():
            try:
                packed = fcntl.ioctl(s.fileno(), 0x8915, struct.pack("256s", name[:15].encode()))  # SIOCGIFADDR
            except OSError:  # no IPv4 address on it
                continue
            out.append(socket.inet_ntoa(packed[20:24]))
    return out


def _identity() -> dict[str, Any]:
    import socket

    return {"host": socket.gethostname(), "addresses": local_addresses(), "pid": os.getpid()}


def _is_peer(peer: str, answer: dict[str, Any]) -> bool:
    import socket

    addresses = [str(a) for a in answer.get("addresses", [])]
    if peer in (answer.get("host"), *addresses):
        return True
    try:
        return socket.gethostbyname(peer) in addresses
    except OSError:
        return False


class _PingNode:
    def __init__(self, domain_id: int) -> None:
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.node import Node

        from pliant_core.contract import load_contract
        from pliant_nodes.interfaces import message_class, qos_profile

        self.rclpy = rclpy
        self.ctx = Context()
        rclpy.init(context=self.ctx, domain_id=domain_id, args=[])
        self.node = Node(f"pliant_doctor_{os.getpid()}", context=self.ctx, enable_rosout=False,
                         start_parameter_services=False)
        self.ex = SingleThreadedExecutor(context=self.ctx)
        self.ex.add_node(self.node)
        c = load_contract()
        self.ping_spec, self.pong_spec = c.topic("doctor_ping"), c.topic("doctor_pong")
        self.String = message_class(self.ping_spec.type)
        self.qos = qos_profile

    def publisher(self, spec: Any) -> Any:
        return self.node.create_publisher(self.String, spec.name, self.qos(spec.qos))

    def subscribe(self, spec: Any, cb: Any) -> None:
        self.node.create_subscription(self.String, spec.name, cb, self.qos(spec.qos))

    def spin(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.ex.spin_once(timeout_sec=min(0.02, max(end - time.monotonic(), 0.0)))

    def close(self) -> None:
        self.node.destroy_node()
        self.rclpy.try_shutdown(context=self.ctx)


def answer(domain_id: int, duration_s: float) -> int:
    """Echo every ping for ``duration_s`` s (0 = until Ctrl-C)."""
    import json

    me = _identity()
    n = _PingNode(domain_id)
    pub = n.publisher(n.pong_spec)
    count = [0]

    def on_ping(msg: Any) -> None:
        try:
            ping = json.loads(msg.data)
        except (ValueError, AttributeError):
            return
        pub.publish(n.String(data=json.dumps({**ping, "answer": me})))
        count[0] += 1

    n.subscribe(n.ping_spec, on_ping)
    print(f"answering pings on ROS_DOMAIN_ID={domain_id} as {me['host']} {me['addresses']} "
          f"({'until Ctrl-C' if not duration_s else f'for {duration_s:g} s'})", flush=True)
    try:
        end = time.monotonic() + (duration_s or 1e12)
        while time.monotonic() < end:
            n.spin(0.5)
    except KeyboardInterrupt:
        pass
    finally:
        n.close()
    print(f"answered {count[0]} pings", flush=True)
    return 0


def check_peers(domain_id: int, peers: list[str], *, count: int = 20, timeout_s: float = 15.0) -> int:
    """A pub/sub round trip to each peer (its ``doctor --answer``): latency per peer; 1 if one
    does not answer within ``timeout_s``."""
    import json
    import statistics

    me = _identity()
    n = _PingNode(domain_id)
    pub = n.publisher(n.ping_spec)
    sent: dict[int, float] = {}
    rtts: dict[str, list[float]] = {p: [] for p in peers}
    who: dict[str, dict[str, Any]] = {}

    def on_pong(msg: Any) -> None:
        now = time.monotonic()
        try:
            pong = json.loads(msg.data)
        except (ValueError, AttributeError):
            return
        if pong.get("from") != me["pid"] or pong.get("seq") not in sent:
            return
        for peer in peers:
            if _is_peer(peer, pong.get("answer") or {}):
                rtts[peer].append(now - sent[pong["seq"]])
                who[peer] = pong["answer"]

    n.subscribe(n.pong_spec, on_pong)
    seq = 0
    deadline = time.monotonic() + timeout_s
    try:
        while time.monotonic() < deadline and any(len(v) < count for v in rtts.values()):
            seq += 1
            sent[seq] = time.monotonic()
            pub.publish(n.String(data=json.dumps({"from": me["pid"], "seq": seq})))
            n.spin(0.05)
        n.spin(0.3)
    finally:
        n.close()
    print(f"peers            : {', '.join(peers)} (ROS_STATIC_PEERS={os.environ.get('ROS_STATIC_PEERS', '')!r}, "
          f"discovery {os.environ.get('ROS_AUTOMATIC_DISCOVERY_RANGE', '')})")
    failed = 0
    for peer in peers:
        r = sorted(1e3 * x for x in rtts[peer])
        if r:
            a = who[peer]
            print(f"  {peer:<15}: OK — round trip {statistics.median(r):.2f} ms median (min {r[0]:.2f}, max "
                  f"{r[-1]:.2f}) over {len(r)} pings; answered by {a.get('host')} {a.get('addresses')}")
        else:
            failed += 1
            print(f"  {peer:<15}: FAILED — no answer within {timeout_s:g} s. On that host run `scripts/pliant doctor "
                  f"--answer --peers <this host>` with ROS_DOMAIN_ID={domain_id}; DDS needs UDP 7400 + 250 × domain "
                  f"(discovery) and the ports above it open both ways (see \"Across machines\" in "
                  f"src/pliant_orchestrator/README.md)")
    return 1 if failed else 0
