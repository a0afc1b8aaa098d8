"""One host vs two (``scripts/pliant bench hosts``; root: it makes two network namespaces
joined by a veth, as the multi-host tests do). Side by side in one run, DDS over UDP only:

1. the DDS round trip of ``doctor --peers``: to an answerer on the same host vs on the other;
2. ``needle_insertion`` on host A alone vs split (A: actuator and tracker; B: EKF, controller,
   target and monitor): the needle loop's latency as ``needle_controller`` measures it (pose
   capture to command, in sim time, 10 ms steps), the tip error and the wall time.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

from pliant_orchestrator.testhosts import Host, two_hosts, unavailable

ROOT = Path(__file__).resolve().parents[2]
ENV = {**os.environ, "FASTDDS_BUILTIN_TRANSPORTS": "UDPv4"}
DOMAIN = "66"
CLI = [sys.executable, "-m", "pliant_orchestrator.cli"]


def round_trip(pinger: Host, answerer: Host) -> float:
    answer = subprocess.Popen(answerer.command(*CLI, "doctor", "--domain-id", DOMAIN, "--answer", "--peers",
                                               pinger.address, "--duration", "60"),
                              cwd=ROOT, env=ENV, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        out = subprocess.run(pinger.command(*CLI, "doctor", "--domain-id", DOMAIN, "--peers", answerer.address),
                             cwd=ROOT, env=ENV, capture_output=True, text=True, timeout=120, check=False).stdout
    finally:
        answer.kill()
        answer.wait()
    line = next((x for x in out.splitlines() if "round trip" in x), "")
    return float(line.split("round trip ")[1].split(" ms")[0]) if line else float("nan")


def needle(parts: list[tuple[Host, Host, tuple[str, ...], tuple[str, ...]]], out: Path) -> dict[str, Any]:
    procs = []
    for i, (host, peer, only, extra) in enumerate(parts):
        args = ["run", "needle_insertion", "--quiet", "--domain-id", DOMAIN, "--run-dir", str(out / str(i)),
                "--peers", peer.address, *(("--only", ",".join(only)) if only else ()), *extra]
        procs.append(subprocess.Popen(host.command(*CLI, *args), cwd=ROOT, env=ENV, stdout=subprocess.DEVNULL,
                                      stderr=subprocess.DEVNULL))
    codes = [p.wait(timeout=600) for p in procs]
    ends = json.loads((out / str(len(parts) - 1) / "summary.json").read_text())
    m = ends["metrics"]
    return {"codes": codes, "p50": m.get("loop_latency_p50_s"), "p99": m.get("loop_latency_p99_s"),
            "tip": m.get("tip_error_m"), "wall": ends["wall_time_s"]}


def main() -> int:
    argparse.ArgumentParser(prog="pliant bench hosts", description=__doc__,
                            formatter_class=argparse.RawDescriptionHelpFormatter).parse_args()
    why = unavailable()
    if why:
        print(f"bench hosts: {why}", file=sys.stderr)
        return 2
    with two_hosts(tag=4242) as (a, b), tempfile.TemporaryDirectory(prefix="pliant-bench-hosts-") as tmp:
        same, across = round_trip(a, a), round_trip(a, b)
        one = needle([(a, b, (), ())], Path(tmp) / "one")
        split = needle([(a, b, ("needle_actuator", "magnetic_tracker"), ()),
                        (b, a, ("needle_ekf", "needle_controller", "needle_target", "needle_monitor"),
                         ("--ends-run",))], Path(tmp) / "split")
    print("One host vs two (network namespaces on this machine, a veth between them, DDS over UDP):")
    print(f"  doctor round trip      same host {same:7.2f} ms   other host {across:7.2f} ms   ratio "
          f"{across / same:.2f}")
    for label, r in (("needle, one host", one), ("needle, split A/B", split)):
        print(f"  {label:<22} loop latency p50 {1e3 * (r['p50'] or float('nan')):5.1f} ms  p99 "
              f"{1e3 * (r['p99'] or float('nan')):5.1f} ms  tip error {1e3 * (r['tip'] or float('nan')):.3f} mm  "
              f"wall {r['wall']:.1f} s  exit {r['codes']}")
    print("  (loop latency: pose capture to command, sim time in 10 ms steps, as needle_controller measures it)")
    return 0 if all(c == 0 for r in (one, split) for c in r["codes"]) else 1


if __name__ == "__main__":
    sys.exit(main())
