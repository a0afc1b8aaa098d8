"""``bag info``: storage, files, size, duration, and per topic its type, count, frequency,
size and QoS — read from the messages themselves. A bag whose messages cannot be read here
(e.g. a serialization format other than CDR) still shows what its ``metadata.yaml`` says."""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from datetime import UTC, datetime
from pathlib import Path

import yaml
from rosbags.interfaces import Qos
from rosbags.rosbag2.metadata import parse_qos

from pliant_bag.errors import BagUnsupported
from pliant_bag.reader import Bag


@dataclass
class TopicInfo:
    name: str
    type: str
    count: int
    rate_hz: float
    qos: str
    size_bytes: int = 0
    serialization_format: str = "cdr"
    decodable: bool = True


@dataclass
class BagInfo:
    path: Path
    storage: str
    size_bytes: int
    start_ns: int
    end_ns: int
    messages: int
    topics: list[TopicInfo] = field(default_factory=list)
    files: list[str] = field(default_factory=list)
    custom: dict[str, str] = field(default_factory=dict)
    note: str = ""  # why only metadata.yaml was shown

    @property
    def duration_s(self) -> float:
        return (self.end_ns - self.start_ns) * 1e-9

    def render(self) -> str:
        def when(ns: int) -> str:
            if not self.messages:
                return "-"
            return datetime.fromtimestamp(ns // 10**9, UTC).strftime("%Y-%m-%dT%H:%M:%S") + f".{ns % 10**9:09d}Z"

        lines = [f"bag:       {self.path}", f"storage:   {self.storage} ({', '.join(self.files)})",
                 f"size:      {_size(self.size_bytes)}", f"duration:  {(self.end_ns - self.start_ns) / 1e9:.9f} s",
                 f"start:     {when(self.start_ns)}", f"end:       {when(self.end_ns)}",
                 f"messages:  {self.messages}"]
        if self.note:
            lines.append(f"note:      {self.note}")
        lines.append("topics:")
        width = max((len(t.name) for t in self.topics), default=10)
        twidth = max((len(t.type) for t in self.topics), default=10)
        for t in self.topics:
            extra = "" if t.decodable else "  (type unknown here: copied, not decoded)"
            fmt = "" if t.serialization_format == "cdr" else f"  format: {t.serialization_format}"
            lines.append(f"  {t.name:<{width}}  {t.type:<{twidth}} {t.count:>8} msgs  {_rate(t.rate_hz):>11}  "
                         f"{_size(t.size_bytes):>10}  qos: {t.qos}{fmt}{extra}")
        for k, v in sorted(self.custom.items()):
            lines.append(f"custom:    {k} = {v if len(v) < 200 else v[:200] + '…'}")
        return "\n".join(lines)

    def to_json(self) -> str:
        d = asdict(self)
        d["path"] = str(self.path)
        d["duration_s"] = self.duration_s
        return json.dumps(d, indent=2)


def _size(n: int) -> str:
    for unit, scale in (("GB", 1e9), ("MB", 1e6), ("kB", 1e3)):
        if n >= scale:
            return f"{n / scale:.3f} {unit}"
    return f"{n} B"


def _rate(hz: float) -> str:
    return f"{hz:.4g} Hz" if hz else "- Hz"


def _qos_summary(qos: list[Qos]) -> str:
    if not qos:
        return "-"
    q = qos[0]
    return f"{q.reliability.name.lower()}/{q.durability.name.lower()}/depth {q.depth}"


def _sizes(path: Path) -> tuple[int, list[str]]:
    if path.is_file():
        return path.stat().st_size, [path.name]
    files = sorted(p.name for p in path.iterdir() if p.suffix in (".mcap", ".db3", ".zstd"))
    return sum(p.stat().st_size for p in path.iterdir() if p.is_file()), files


def info(path: Path) -> BagInfo:
    path = Path(path)
    try:
        bag = Bag(path)
    except BagUnsupported as exc:
        return _from_metadata(path, str(exc))
    with bag:
        first: dict[str, int] = {}
        last: dict[str, int] = {}
        count: dict[str, int] = {}
        size: dict[str, int] = {}
        for conn, ts, data in bag.messages():
            t = conn.topic
            first.setdefault(t, ts)
            last[t] = ts
            count[t] = count.get(t, 0) + 1
            size[t] = size.get(t, 0) + len(data)
        topics: list[TopicInfo] = []
        seen: set[str] = set()
        for c in sorted(bag.connections, key=lambda c: c.topic):
            if c.topic in seen:
                continue
            seen.add(c.topic)
            n = count.get(c.topic, 0)
            span = last.get(c.topic, 0) - first.get(c.topic, 0)
            topics.append(TopicInfo(c.topic, c.msgtype, n, (n - 1) / (span * 1e-9) if n > 1 and span > 0 else 0.0,
                                    _qos_summary(c.ext.offered_qos_profiles),  # type: ignore[union-attr]
                                    size.get(c.topic, 0), decodable=bag.decodable(c.msgtype)))
        custom = {str(k): str(v) for k, v in (bag.metadata.get("custom_data") or {}).items()}
        total, files = _sizes(path)
        n = sum(count.values())
        return BagInfo(path=path, storage=bag.storage, size_bytes=total, start_ns=min(first.values(), default=0),
                       end_ns=max(last.values(), default=0), messages=n, topics=topics, files=files, custom=custom)


def _from_metadata(path: Path, why: str) -> BagInfo:
    meta = yaml.safe_load((path / "metadata.yaml").read_text(encoding="utf-8"))["rosbag2_bagfile_information"]
    topics = []
    for t in meta.get("topics_with_message_count") or []:
        tm = t["topic_metadata"]
        try:
            qos = _qos_summary(parse_qos(tm.get("offered_qos_profiles") or []))
        except Exception:  # an unreadable QoS string is shown as unknown
            qos = "?"
        topics.append(TopicInfo(tm["name"], tm["type"], int(t.get("message_count", 0)), 0.0, qos,
                                serialization_format=str(tm.get("serialization_format", "?")), decodable=False))
    start = int((meta.get("starting_time") or {}).get("nanoseconds_since_epoch", 0))
    dur = int((meta.get("duration") or {}).get("nanoseconds", 0))
    total, files = _sizes(path)
    custom = {str(k): str(v) for k, v in (meta.get("custom_data") or {}).items()}
    return BagInfo(path=path, storage=str(meta.get("storage_identifier", "?")), size_bytes=total, start_ns=start,
                   end_ns=start + dur, messages=int(meta.get("message_count", 0)), topics=sorted(
                       topics, key=lambda t: t.name), files=files, custom=custom,
                   note=f"from metadata.yaml only ({why.split(': ', 1)[-1]})")
