"""Two test hosts on one machine: network namespaces joined by a veth pair, with addresses
from the benchmarking range 198.18.0.0/15 (RFC 2544: never routed, for test hosts). For the
multi-host tests and ``scripts/pliant bench hosts``; needs root and iproute2's ``ip``.
Everything made is removed on exit, processes inside included."""

from __future__ import annotations

import os
import shutil
import subprocess
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass


def ip(*args: str, check: bool = True) -> subprocess.CompletedProcess[str]:
    return subprocess.run(["ip", *args], capture_output=True, text=True, check=check, timeout=30)


def unavailable() -> str | None:
    """Why test hosts cannot be made here (None when they can)."""
    if os.geteuid() != 0:
        return "needs root to create network namespaces (ip netns)"
    if shutil.which("ip") is None:
        return "needs iproute2's ip command"
    probe = f"plprobe{os.getpid()}"
    res = ip("netns", "add", probe, check=False)
    if res.returncode != 0:
        return f"cannot create a network namespace here: {res.stderr.strip()}"
    ip("netns", "del", probe, check=False)
    return None


@dataclass(frozen=True)
class Host:
    ns: str  # network namespace
    address: str  # IPv4 on the veth
    device: str

    def command(self, *argv: str) -> list[str]:
        """``argv`` run inside this host."""
        return ["ip", "netns", "exec", self.ns, *argv]

    def unplug(self) -> None:
        """Take this host off the link (as if its cable were pulled)."""
        ip("-n", self.ns, "link", "set", self.device, "down")


@contextmanager
def two_hosts(tag: int | None = None) -> Iterator[tuple[Host, Host]]:
    tag = os.getpid() % 10000 if tag is None else tag
    subnet = f"198.18.{tag % 250}"
    a = Host(f"plA{tag}", f"{subnet}.1", f"vplA{tag}")
    b = Host(f"plB{tag}", f"{subnet}.2", f"vplB{tag}")
    try:
        for h in (a, b):
            ip("netns", "add", h.ns)
        ip("link", "add", a.device, "type", "veth", "peer", "name", b.device)
        for h in (a, b):
            ip("link", "set", h.device, "netns", h.ns)
            ip("-n", h.ns, "addr", "add", f"{h.address}/24", "dev", h.device)
            ip("-n", h.ns, "link", "set", h.device, "up")
            ip("-n", h.ns, "link", "set", "lo", "up")
        yield a, b
    finally:
        for h in (a, b):
            for pid in ip("netns", "pids", h.ns, check=False).stdout.split():
                subprocess.run(["kill", "-9", pid], check=False)
            ip("netns", "del", h.ns, check=False)
