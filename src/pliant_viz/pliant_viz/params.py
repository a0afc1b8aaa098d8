"""The live-view nodes' parameter tables (apart from the nodes, so that checking a scenario
does not load the Foxglove server library)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from pliant_core.errors import ConfigError
from pliant_core.params import Param

# foxglove-sdk 0.30 queues a client's time messages (and channel advertisements) in a queue
# of ``backlog`` entries too, but unlike data it disconnects the client when that queue is
# full (measured: backlog 16, 20 time messages queued while the client did not read: dropped;
# 100,000 data messages: only the oldest dropped). The queue must hold this long of time.
TIME_QUEUE_S = 10.0

BRIDGE_PARAMS: dict[str, Param] = {
    "port": Param(8765, "WebSocket port (0 = any free one; the URL is logged and written to "
                  "<run dir>/foxglove.json)", 0, 65535),
    "host": Param("127.0.0.1", "address to listen on: 127.0.0.1 = this host only, 0.0.0.0 = every interface"),
    "topics": Param("", "comma-separated topic names to offer (\"\" = every topic in the graph)"),
    "include": Param("", "regular expression a topic name must match (\"\" = any)"),
    "exclude": Param("", "regular expression of topic names not to offer"),
    "scan_period_s": Param(0.5, "how often the graph is scanned for topics that appear or vanish, s", 0.01, 60.0),
    "backlog": Param(1024, "messages queued per client before the oldest is dropped (with sim_time at least "
                     "10 s of time_rate_hz)", 1, 1000000),
    "depth": Param(10, "ROS subscription queue depth of a relayed topic", 1, 100000),
    "take_batch": Param(0, "messages relayed per callback beyond the one delivered, from what is already queued "
                           "on that topic (0 = none)", 0, 100000),
    "sim_time": Param(False, "the graph runs on /clock: send its time to clients (Foxglove's time capability) and "
                      "stamp every message with it"),
    "time_rate_hz": Param(20.0, "with sim_time: how often the clock's time is sent to clients, Hz "
                          "(0 = never)", 0.0, 1000.0),
}

MARKER_PARAMS: dict[str, Param] = {
    "task": Param("shape", "what to draw: shape | target | needle", choices=("shape", "target", "needle")),
    "rate_hz": Param(10.0, "marker publishing rate, Hz", 0.1, 100.0),
    "desired_shape": Param("", "shape task: the desired curve as the shape planner's desired_shape JSON "
                           "(\"\" = not drawn)"),
    "goal": Param([0.0], "target task: the goal [x, y], m ([0.0] = not drawn)"),
    "force_scale": Param(0.005, "shape task: arrow length per newton of finger force, m/N", 0.0, 10.0),
    "trail_points": Param(2000, "longest path kept per moving point", 2, 1000000),
    "trail_step": Param(0.0002, "a path keeps one point per this much travel, m", 0.0, 1.0),
    "covariance_sigma": Param(3.0, "needle task: the covariance ellipsoid's size in standard deviations",
                              0.1, 10.0),
}


def check_time_queue(p: Mapping[str, Any]) -> None:
    """ConfigError when, with ``sim_time``, ``backlog`` holds less than TIME_QUEUE_S of time
    messages: a client that stops reading that long would be disconnected, not just lose
    old data (a test's client reading in a busy process was, at backlog 16)."""
    sim_time = bool(p.get("sim_time", BRIDGE_PARAMS["sim_time"].default))
    rate = float(p.get("time_rate_hz", BRIDGE_PARAMS["time_rate_hz"].default))
    backlog = int(p.get("backlog", BRIDGE_PARAMS["backlog"].default))
    need = int(-(-TIME_QUEUE_S * rate // 1))
    if sim_time and rate > 0 and backlog < need:
        raise ConfigError(f"backlog {backlog} holds {backlog / rate:.2g} s of time messages at time_rate_hz {rate:g}: "
                          f"a client that stops reading that long is disconnected by the server; use backlog >= "
                          f"{need} (or time_rate_hz <= {backlog / TIME_QUEUE_S:g})")
