"""Per-topic accounting of the messages the middleware reports lost (no ROS).

DDS reports a "sample lost" event both for a real gap in a stream and, for a volatile reader
that matched a writer which had already published, for the samples before the match (Fast
DDS documents the latter: every sample before the matching counts as lost). Those earlier
samples were never the recorder's to record: the bag starts later than the publisher, it has
no hole. :class:`LossLedger` keeps the two apart: a loss reported before the topic's first
message was taken — or, on the first message, not more than the samples its publication
sequence number says came before it — is a *join* loss; any other is a loss in the recording.

rclpy handles a ready event before a ready message of the same wait, so a join loss that
the middleware signals together with the first sample after it is seen with nothing recorded.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass
class TopicLosses:
    recorded: int = 0
    lost: int = 0
    before_first: int = 0
    first_sequence: int | None = None  # publication sequence number of the first message

    def as_dict(self) -> dict[str, int]:
        return {"recorded": self.recorded, "lost": self.lost, "lost_before_first": self.before_first}


class LossLedger:
    """Counts recorded messages and reported losses per topic."""

    def __init__(self) -> None:
        self.topics: dict[str, TopicLosses] = {}

    def topic(self, name: str) -> TopicLosses:
        return self.topics.setdefault(name, TopicLosses())

    def message(self, name: str, sequence: int | None = None) -> None:
        """A message was recorded; ``sequence`` is its publication sequence number (1-based
        per writer) when the middleware gives one."""
        t = self.topic(name)
        if t.recorded == 0:
            t.first_sequence = sequence
        t.recorded += 1

    def lost(self, name: str, count: int) -> None:
        """The middleware reports ``count`` more messages lost on ``name``."""
        if count <= 0:
            return
        t = self.topic(name)
        room = (t.first_sequence - 1 - t.before_first) if t.first_sequence is not None else 0
        if t.recorded == 0 or (t.recorded == 1 and count <= room):
            t.before_first += count
        else:
            t.lost += count

    def totals(self) -> tuple[int, int, int]:
        """(recorded, lost in the recording, lost before the first message) over all topics."""
        ts = self.topics.values()
        return sum(t.recorded for t in ts), sum(t.lost for t in ts), sum(t.before_first for t in ts)

    def as_dict(self) -> dict[str, dict[str, int]]:
        return {name: t.as_dict() for name, t in sorted(self.topics.items()) if t.recorded}
