"""Live-view cost (``scripts/pliant bench foxglove``): the default scenario with
``--foxglove``, side by side in one run of this script —

1. no client connected (the bridge only scans the graph);
2. one client subscribed to every channel, as each is advertised (every topic at the
   scenario's full rate);
3. for comparison, no bridge but the recorder (``--record``): another node that takes every
   contract topic of the same run (its CPU and messages per second on the same lines).

For each: the bridge's CPU (fraction of one core, readiness to stop, from summary.json), the
messages it relayed per second of run, what the client received, and whether the run met
its expectations. Goal: < 10 % of a core with every channel subscribed. Arguments are passed
to both runs (``scripts/pliant bench foxglove --set foxglove_bridge.scan_period_s=2``).
"""

from __future__ import annotations

import argparse
import json
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect

ROOT = Path(__file__).resolve().parents[2]
GOAL = 0.10


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class Everything:
    """A client that subscribes to every channel it is offered and counts what arrives."""

    def __init__(self, url: str) -> None:
        self.messages = 0
        self.bytes = 0
        self.channels = 0
        self.per_topic: dict[str, int] = {}
        self.topic_of: dict[int, str] = {}
        deadline = time.monotonic() + 60
        while True:
            try:
                self.ws = connect(url, subprotocols=["foxglove.sdk.v1"], legacy=True)  # type: ignore[list-item]
                break
            except OSError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.2)
        self.thread = threading.Thread(target=self.read, daemon=True)
        self.thread.start()

    def read(self) -> None:
        next_id = 1
        try:
            for frame in self.ws:
                if isinstance(frame, str):
                    msg = json.loads(frame)
                    if msg.get("op") == "advertise":
                        subs = [{"id": next_id + i, "channelId": c["id"]} for i, c in enumerate(msg["channels"])]
                        self.topic_of.update({next_id + i: c["topic"] for i, c in enumerate(msg["channels"])})
                        next_id += len(subs)
                        self.channels += len(subs)
                        self.ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
                elif frame[0] == 1:
                    topic = self.topic_of.get(int.from_bytes(frame[1:5], "little"), "?")
                    self.per_topic[topic] = self.per_topic.get(topic, 0) + 1
                    self.messages += 1
                    self.bytes += len(frame) - 13
        except ConnectionClosed:
            pass


def run(with_client: bool, out: Path, extra: list[str], *, record: bool = False) -> dict[str, Any]:
    port = free_port()
    run_dir = out / ("record" if record else "client" if with_client else "idle")
    how = ["--record"] if record else ["--foxglove", str(port), *extra]
    cmd = [sys.executable, "-m", "pliant_orchestrator.cli", "run", "--quiet", "--domain-id", "auto",
           "--run-dir", str(run_dir), *how]
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT)
    client = Everything(f"ws://127.0.0.1:{port}") if with_client else None
    code = proc.wait(timeout=900)
    summary = json.loads((run_dir / "summary.json").read_text())
    node = summary["nodes"]["recorder" if record else "foxglove_bridge"]
    run_s = float(summary.get("run_time_s") or summary["wall_time_s"])
    count = summary["metrics"].get("bag_messages" if record else "foxglove_relayed", 0.0)
    return {"code": code, "ok": summary["ok"], "cpu": node.get("cpu_core_fraction"), "relayed": count, "run_s": run_s,
            "received": client.messages if client else 0, "mb": client.bytes / 1e6 if client else 0.0,
            "channels": client.channels if client else 0, "per_topic": client.per_topic if client else {},
            "rms_rel": summary["metrics"].get("rms_error_final_rel")}


def main() -> int:
    with tempfile.TemporaryDirectory(prefix="pliant-bench-foxglove-") as tmp:
        # The rest goes to both runs' `pliant run`, e.g. --set foxglove_bridge.scan_period_s=2.
        _, extra = argparse.ArgumentParser(prog="pliant bench foxglove", description=__doc__,
                                           formatter_class=argparse.RawDescriptionHelpFormatter).parse_known_args()
        rows = [("no client", run(False, Path(tmp), extra)), ("every channel", run(True, Path(tmp), extra)),
                ("recorder", run(False, Path(tmp), extra, record=True))]
    print("Foxglove bridge, default scenario (shape_ellipse), side by side:")
    print(f"{'':14} {'bridge CPU':>10} {'relayed/s':>10} {'client got':>10} {'MB':>6} {'channels':>8} "
          f"{'run ok':>6} {'RMS/R':>9}")
    for label, r in rows:
        cpu = "n/a" if r["cpu"] is None else f"{100 * r['cpu']:.1f} %"
        print(f"{label:14} {cpu:>10} {r['relayed'] / r['run_s']:>10.0f} {r['received']:>10} {r['mb']:>6.1f} "
              f"{r['channels']:>8} {r['ok']!s:>6} {r['rms_rel']:>9.2e}")
    rec = rows[2][1]
    if rec["cpu"] and rows[1][1]["cpu"]:
        print(f"bridge (every channel) ÷ recorder, CPU per message: "
              f"{(rows[1][1]['cpu'] / max(rows[1][1]['relayed'], 1)) / (rec['cpu'] / max(rec['relayed'], 1)):.2f}")
    busy = rows[1][1]
    print("received per topic: " + ", ".join(f"{t} {n}" for t, n in sorted(busy["per_topic"].items())))
    if busy["cpu"] is not None:
        print(f"every channel: {100 * busy['cpu']:.1f} % of a core = {busy['cpu'] / GOAL:.2f} × the 10 % goal "
              f"({'met' if busy['cpu'] < GOAL else 'NOT met'}); idle → all: "
              f"{busy['cpu'] / max(rows[0][1]['cpu'] or 1e-9, 1e-9):.1f} ×")
    return 0 if all(r["ok"] for _, r in rows) else 1  # (the recorder row's "client got" is 0: no client)


if __name__ == "__main__":
    sys.exit(main())
