"""QoS between rclpy and rosbags (rosbag2's offered_qos_profiles)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from rclpy.duration import Duration
from rclpy.qos import DurabilityPolicy, HistoryPolicy, LivelinessPolicy, QoSProfile, ReliabilityPolicy
from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime


def _time(d: Any) -> QosTime:
    ns = int(d.nanoseconds) if hasattr(d, "nanoseconds") else 0
    # rmw reports "infinite" as a huge value; rosbag2 stores such as 0x7FFFFFFF s.
    if ns >= 2**63 - 1 or ns < 0:
        return QosTime(sec=2147483647, nsec=4294967295)
    return QosTime(sec=ns // 10**9, nsec=ns % 10**9)


def to_bag(profile: QoSProfile) -> Qos:
    return Qos(history=QosHistory(int(profile.history)), depth=int(profile.depth),
               reliability=QosReliability(int(profile.reliability)), durability=QosDurability(int(profile.durability)),
               deadline=_time(profile.deadline), lifespan=_time(profile.lifespan),
               liveliness=QosLiveliness(int(profile.liveliness)),
               liveliness_lease_duration=_time(profile.liveliness_lease_duration),
               avoid_ros_namespace_conventions=bool(profile.avoid_ros_namespace_conventions))


def for_subscription(offered: Sequence[QoSProfile], depth: int = 1000) -> QoSProfile:
    """What a recorder subscribes with: reliable only if every publisher is, transient_local
    only if every publisher is (as rosbag2 adapts), keep-last ``depth``."""
    reliable = bool(offered) and all(p.reliability == ReliabilityPolicy.RELIABLE for p in offered)
    latched = bool(offered) and all(p.durability == DurabilityPolicy.TRANSIENT_LOCAL for p in offered)
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                      reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)


def for_playback(recorded: Sequence[Qos], default_depth: int = 1000) -> QoSProfile:
    """The recorded publisher QoS (reliability, durability) for the player's publisher. The
    depth is the recorded one when known; rmw reports 0 for other processes' publishers, and
    then a volatile topic gets ``default_depth`` (bursts are played without loss) and a
    transient_local one 1 (late joiners get the last message, as from a latched publisher)."""
    if not recorded:
        return QoSProfile(depth=default_depth)
    q = recorded[0]
    rel = ReliabilityPolicy.BEST_EFFORT if q.reliability == QosReliability.BEST_EFFORT else ReliabilityPolicy.RELIABLE
    dur = DurabilityPolicy.TRANSIENT_LOCAL if q.durability == QosDurability.TRANSIENT_LOCAL else \
        DurabilityPolicy.VOLATILE
    depth = int(q.depth) if q.depth > 0 else (1 if dur == DurabilityPolicy.TRANSIENT_LOCAL else default_depth)
    lifespan = Duration(seconds=q.lifespan.sec, nanoseconds=q.lifespan.nsec) \
        if 0 < q.lifespan.sec < 2147483647 else None
    profile = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth, reliability=rel, durability=dur,
                         liveliness=LivelinessPolicy.AUTOMATIC)
    if lifespan is not None:
        profile.lifespan = lifespan
    return profile
