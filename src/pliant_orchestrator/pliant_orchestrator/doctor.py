"""``pliant doctor``: what ROS 2 is in use, and whether two processes can talk."""

from __future__ import annotations

import os
import threading
import time
from importlib import metadata
from pathlib import Path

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
