"""Bags on disk, without ROS: writing, info, export and recovery (rosbags; mcap for recovery).

Bags are rosbag2 directories (``metadata.yaml`` plus MCAP or sqlite3 files) as the real
``ros2 bag`` writes and reads them. The recorder writes through :class:`BagWriter`; a bag
whose writer was killed has no ``metadata.yaml`` (and an MCAP file without its summary):
:func:`recover` reads every complete chunk (MCAP) or committed row (sqlite3) and rewrites a
valid bag in place.
"""

from __future__ import annotations

import csv
import heapq
import json
import re
import shutil
import sqlite3
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from rosbags.interfaces import Connection, Qos
from rosbags.rosbag2 import Reader, StoragePlugin, Writer
from rosbags.rosbag2.enums import CompressionFormat, CompressionMode
from rosbags.rosbag2.metadata import parse_qos
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

from pliant_core.errors import ConfigError, PliantError

STORAGES = {"mcap": StoragePlugin.MCAP, "sqlite3": StoragePlugin.SQLITE3}
FLUSH_EVERY = 1000  # messages between sqlite3 commits (the recorder also flushes every second)


class BagError(PliantError, ValueError):
    """A bag cannot be read, written or recovered; the message says why."""


@lru_cache(maxsize=1)
def typestore() -> Typestore:
    """Jazzy's standard types plus any ``.msg`` in ``msg_definitions/`` (as ``pliant_msgs/msg/Name``)."""
    store = get_typestore(Stores.ROS2_JAZZY)
    root = Path(__file__).resolve().parents[3] / "msg_definitions"
    for msg in sorted(root.glob("*.msg")) if root.is_dir() else []:
        store.register(get_types_from_msg(msg.read_text(encoding="utf-8"), f"pliant_msgs/msg/{msg.stem}"))
    return store


class BagWriter:
    """A rosbag2 bag being written: one connection per topic, raw CDR bytes in.

    With ``split_size_bytes`` or ``split_duration_s`` the bag is split as ``ros2 bag`` splits
    it: files ``<name>_0.mcap``, ``<name>_1.mcap``, … (each a complete rosbags bag while it
    is written, under ``.staging/``) and one ``metadata.yaml`` listing them all at close.
    """

    def __init__(self, path: Path, *, storage: str = "mcap", compression: str = "none",
                 custom: dict[str, str] | None = None, split_size_bytes: int = 0,
                 split_duration_s: float = 0.0) -> None:
        if storage not in STORAGES:
            raise ConfigError(f"storage must be one of {sorted(STORAGES)}, got {storage!r}")
        if compression not in ("none", "zstd"):
            raise ConfigError(f"compression must be none or zstd, got {compression!r}")
        if split_size_bytes < 0 or not split_duration_s >= 0:
            raise ConfigError("split size and split duration must be >= 0 (0 = no splitting)")
        if path.exists():
            raise BagError(f"{path} exists already: choose another output (a bag is never overwritten)")
        self.path, self.storage, self.compression = path, storage, compression
        self.custom = dict(custom or {})
        self.split_size = int(split_size_bytes)
        self.split_ns = int(split_duration_s * 1e9)
        self.split = bool(self.split_size or self.split_ns)
        self.topics: dict[str, tuple[str, list[Qos]]] = {}
        self.files: list[str] = []
        self.part_meta: list[dict[str, Any]] = []
        self.counts: dict[str, int] = {}
        self.unflushed = 0
        self.store = typestore()
        if self.split:
            (path / ".staging").mkdir(parents=True)
        self._open_part()

    def _part_dir(self) -> Path:
        return self.path / ".staging" / f"{self.path.name}_{len(self.files)}" if self.split else self.path

    def _open_part(self) -> None:
        self.writer = Writer(self._part_dir(), version=9, storage_plugin=STORAGES[self.storage])
        if self.compression == "zstd":
            self.writer.set_compression(CompressionMode.MESSAGE, CompressionFormat.ZSTD)
        self.writer.open()
        self.connections: dict[str, Connection] = {}
        for topic, (msgtype, qos) in self.topics.items():
            self.connections[topic] = self.writer.add_connection(topic, msgtype, typestore=self.store,
                                                                 offered_qos_profiles=qos)
        self.part_bytes = 0
        self.part_start: int | None = None

    def _close_part(self) -> None:
        for k, v in self.custom.items():
            self.writer.set_custom_data(k, v)
        self.writer.close()
        if not self.split:
            return
        part = self._part_dir()
        meta = yaml.safe_load((part / "metadata.yaml").read_text(encoding="utf-8"))["rosbag2_bagfile_information"]
        for name in meta["relative_file_paths"]:
            (part / name).rename(self.path / name)
            self.files.append(name)
        self.part_meta.append(meta)
        shutil.rmtree(part)

    def add(self, topic: str, msgtype: str, qos: Sequence[Qos] = ()) -> bool:
        """Register a topic; False (nothing written) when its type is unknown to the typestore."""
        if topic in self.connections:
            return True
        if msgtype not in self.store.fielddefs:
            return False
        self.topics[topic] = (msgtype, list(qos))
        self.connections[topic] = self.writer.add_connection(topic, msgtype, typestore=self.store,
                                                             offered_qos_profiles=list(qos))
        self.counts[topic] = 0
        self.flush()  # the topic's row first, so recovered messages always have their topic
        return True

    def write(self, topic: str, timestamp_ns: int, data: bytes) -> None:
        if self.split and self.part_start is not None and (
                (self.split_size and self.part_bytes >= self.split_size)
                or (self.split_ns and timestamp_ns - self.part_start >= self.split_ns)):
            self._close_part()
            self._open_part()
        if self.part_start is None:
            self.part_start = timestamp_ns
        self.writer.write(self.connections[topic], timestamp_ns, data)
        self.counts[topic] += 1
        self.part_bytes += len(data)
        self.unflushed += 1
        if self.unflushed >= FLUSH_EVERY:
            self.flush()

    def flush(self) -> None:
        """Make what was written survive a crash of this process: sqlite3 commits (rosbags
        keeps one transaction open until close); MCAP writes each chunk as it fills."""
        conn = getattr(getattr(self.writer, "storage", None), "conn", None)
        if conn is not None and hasattr(conn, "commit"):
            conn.commit()
        self.unflushed = 0

    def set_custom(self, key: str, value: str) -> None:
        self.custom[key] = value

    def close(self) -> None:
        self._close_part()
        if self.split:
            (self.path / ".staging").rmdir()
            self._write_split_metadata()

    def _write_split_metadata(self) -> None:
        parts = self.part_meta
        meta = dict(parts[0])
        starts = [int(m["starting_time"]["nanoseconds_since_epoch"]) for m in parts if m["message_count"]]
        ends = [int(m["starting_time"]["nanoseconds_since_epoch"]) + int(m["duration"]["nanoseconds"])
                for m in parts if m["message_count"]]
        topics: dict[str, dict[str, Any]] = {}
        for m in parts:
            for t in m["topics_with_message_count"]:
                name = t["topic_metadata"]["name"]
                entry = topics.setdefault(name, {"message_count": 0, "topic_metadata": t["topic_metadata"]})
                entry["message_count"] += int(t["message_count"])
        meta.update(
            relative_file_paths=list(self.files),
            files=[f for m in parts for f in m.get("files", [])],
            message_count=sum(int(m["message_count"]) for m in parts),
            starting_time={"nanoseconds_since_epoch": min(starts) if starts else 0},
            duration={"nanoseconds": (max(ends) - min(starts)) if starts else 0},
            topics_with_message_count=list(topics.values()),
            custom_data=dict(self.custom),
        )
        (self.path / "metadata.yaml").write_text(yaml.safe_dump({"rosbag2_bagfile_information": meta}),
                                                  encoding="utf-8")


# ------------------------------------------------------------------------------------ reading
def open_reader(path: Path) -> Reader:
    if not path.exists():
        raise BagError(f"no bag at {path}")
    if not (path / "metadata.yaml").exists():
        raise BagError(f"{path} has no metadata.yaml: its writer did not close it. Recover it with "
                       f"`scripts/pliant bag reindex {path}`")
    try:
        reader = Reader(path)
        reader.open()
    except Exception as exc:  # rosbags raises its own errors per storage and version
        raise BagError(f"cannot read {path}: {exc}") from None
    return reader


@dataclass
class TopicInfo:
    name: str
    type: str
    count: int
    rate_hz: float
    qos: str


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

    @property
    def duration_s(self) -> float:
        return (self.end_ns - self.start_ns) * 1e-9

    def render(self) -> str:
        from datetime import UTC, datetime

        def when(ns: int) -> str:
            return datetime.fromtimestamp(ns * 1e-9, UTC).isoformat(timespec="milliseconds") if self.messages else "-"

        lines = [f"bag:       {self.path}", f"storage:   {self.storage} ({', '.join(self.files)})",
                 f"size:      {self.size_bytes / 1e6:.3f} MB", f"duration:  {self.duration_s:.3f} s",
                 f"start:     {when(self.start_ns)}", f"end:       {when(self.end_ns)}",
                 f"messages:  {self.messages}", "topics:"]
        width = max((len(t.name) for t in self.topics), default=10)
        for t in self.topics:
            lines.append(f"  {t.name:<{width}}  {t.type:<40} {t.count:>8} msgs  {t.rate_hz:8.2f} Hz  qos: {t.qos}")
        for k, v in sorted(self.custom.items()):
            lines.append(f"custom:    {k} = {v if len(v) < 200 else v[:200] + '…'}")
        return "\n".join(lines)


def _qos_summary(qos: Sequence[Qos]) -> str:
    if not qos:
        return "-"
    q = qos[0]
    return f"{q.reliability.name.lower()}/{q.durability.name.lower()}/depth {q.depth}"


def info(path: Path) -> BagInfo:
    reader = open_reader(path)
    try:
        counts: dict[str, int] = {}
        for c in reader.connections:
            counts[c.topic] = counts.get(c.topic, 0) + c.msgcount
        dur = reader.duration * 1e-9 if reader.message_count > 1 else 0.0
        files = sorted(p.name for p in path.iterdir() if p.suffix in (".mcap", ".db3", ".zstd"))
        size = sum(p.stat().st_size for p in path.iterdir() if p.is_file())
        topics: list[TopicInfo] = []
        for c in sorted(reader.connections, key=lambda c: c.topic):
            if any(t.name == c.topic for t in topics):
                continue
            n = counts[c.topic]
            topics.append(TopicInfo(c.topic, c.msgtype, n, (n - 1) / dur if n > 1 and dur > 1e-6 else 0.0,
                                    _qos_summary(c.ext.offered_qos_profiles)))  # type: ignore[union-attr]
        meta = yaml.safe_load((path / "metadata.yaml").read_text(encoding="utf-8"))["rosbag2_bagfile_information"]
        custom = {str(k): str(v) for k, v in (meta.get("custom_data") or {}).items()}
        return BagInfo(path=path, storage=str(meta.get("storage_identifier", "?")), size_bytes=size,
                       start_ns=reader.start_time if reader.message_count else 0,
                       end_ns=reader.end_time if reader.message_count else 0, messages=reader.message_count,
                       topics=topics, files=files, custom=custom)
    finally:
        reader.close()


def read_messages(reader: Reader, connections: Sequence[Connection], start: int | None = None,
                  stop: int | None = None) -> Iterator[tuple[Connection, int, bytes]]:
    """Like ``Reader.messages``, but a file's topics are matched to the metadata's by name and
    type only: ``ros2 bag`` may store QoS in the db3 that differ from metadata.yaml, and rosbags
    then matches nothing (the realbags' sqlite3 talker is such a bag)."""
    directory = getattr(reader, "storage", None)
    storages = getattr(directory, "storages", None)
    if directory is None or storages is None:
        yield from reader.messages(connections=connections, start=start, stop=stop)
        return
    want = {(c.topic, c.msgtype): c for c in connections}
    compressed = getattr(directory.metadata, "compression_mode", "") == "message"

    def stream(storage: Any) -> Iterator[tuple[Connection, int, bytes]]:
        cmap = {x.id: want[(x.topic, x.msgtype)] for x in storage.connections if (x.topic, x.msgtype) in want}
        conns = [x for x in storage.connections if x.id in cmap]
        if not conns:
            return
        for conn, ts, data in storage.messages(conns, start, stop):
            yield cmap[conn.id], ts, (zstd_decompress(data) if compressed else data)

    yield from heapq.merge(*(stream(s) for s in storages), key=lambda m: m[1])


def zstd_decompress(data: bytes) -> bytes:
    import zstandard

    return bytes(zstandard.ZstdDecompressor().decompress(data))


def messages(path: Path, topics: Sequence[str] | None = None) -> Iterator[tuple[Connection, int, bytes]]:
    """(connection, timestamp ns, raw bytes) in time order, optionally only ``topics``."""
    reader = open_reader(path)
    try:
        conns = [c for c in reader.connections if topics is None or c.topic in topics]
        if topics is not None:
            missing = set(topics) - {c.topic for c in reader.connections}
            if missing:
                raise BagError(f"{path} has no topic(s) {sorted(missing)}; it has "
                               f"{sorted({c.topic for c in reader.connections})}")
        yield from read_messages(reader, conns)
    finally:
        reader.close()


def decode(conn: Connection, data: bytes) -> Any:
    return typestore().deserialize_cdr(data, conn.msgtype)


# ------------------------------------------------------------------------------------ export
def field_value(msg: Any, dotted: str) -> Any:
    """``header.stamp.sec`` → the value; ``poses[0].position.x`` indexes sequences."""
    value = msg
    for part in dotted.split("."):
        m = re.fullmatch(r"([A-Za-z_]\w*)(?:\[(\d+)\])?", part)
        if not m or not hasattr(value, m.group(1)):
            raise BagError(f"field {dotted!r}: {type(value).__name__} has no {part!r}")
        value = getattr(value, m.group(1))
        if m.group(2) is not None:
            value = value[int(m.group(2))]
    return value


def export(path: Path, topic: str, fields: Sequence[str], out: Path) -> int:
    """Write ``t_s`` (bag time) and the chosen fields of every message of ``topic`` to ``out``
    (.csv or .npz by suffix); returns the number of rows. Array fields are flattened."""
    if out.suffix not in (".csv", ".npz"):
        raise ConfigError(f"export file must end in .csv or .npz, got {out.name}")
    if not fields:
        raise ConfigError("export needs at least one field (e.g. --field point.x)")
    rows: list[list[float]] = []
    columns: list[str] | None = None
    for conn, ts, data in messages(path, [topic]):
        msg = decode(conn, data)
        row = [ts * 1e-9]
        names = ["t_s"]
        for f in fields:
            v = field_value(msg, f)
            arr = np.atleast_1d(np.asarray(v, dtype=float)).ravel()
            row += arr.tolist()
            names += [f] if arr.size == 1 else [f"{f}[{i}]" for i in range(arr.size)]
        if columns is None:
            columns = names
        elif len(names) != len(columns):
            raise BagError(f"{f}: the field changes size between messages; export it alone")
        rows.append(row)
    if columns is None:
        raise BagError(f"{topic} has no messages in {path}")
    out.parent.mkdir(parents=True, exist_ok=True)
    if out.suffix == ".csv":
        with out.open("w", newline="", encoding="utf-8") as fh:
            w = csv.writer(fh)
            w.writerow(columns)
            w.writerows(rows)
    else:
        arr = np.asarray(rows, dtype=float)
        arrays: dict[str, Any] = {c: arr[:, i] for i, c in enumerate(columns)}
        np.savez(out, **arrays)
    return len(rows)


# ------------------------------------------------------------------------------------ recovery
@dataclass
class Recovered:
    topics: dict[str, tuple[str, int]]  # topic → (type, messages recovered)
    storage: str
    truncated: bool


def _records_mcap(files: list[Path]) -> tuple[dict[int, tuple[str, str, list[Qos]]], list[tuple[int, int, bytes]],
                                                bool, dict[str, str]]:
    from mcap.exceptions import McapError
    from mcap.records import Channel, Message, Metadata, Schema
    from mcap.stream_reader import StreamReader

    schemas: dict[int, str] = {}
    channels: dict[int, tuple[str, str, list[Qos]]] = {}
    out: list[tuple[int, int, bytes]] = []
    custom: dict[str, str] = {}
    truncated = False
    for f in files:
        with f.open("rb") as fh:
            try:
                for rec in StreamReader(fh).records:
                    if isinstance(rec, Schema):
                        schemas[rec.id] = rec.name
                    elif isinstance(rec, Channel):
                        qos = parse_qos(rec.metadata.get("offered_qos_profiles", "[]") or "[]")
                        channels[rec.id] = (rec.topic, schemas.get(rec.schema_id, ""), qos)
                    elif isinstance(rec, Message):
                        out.append((rec.channel_id, rec.log_time, bytes(rec.data)))
                    elif isinstance(rec, Metadata) and rec.name == "rosbag2":
                        custom.update(rec.metadata)
            except (McapError, EOFError, ValueError, Exception) as exc:  # a truncated tail ends the stream
                truncated = truncated or not isinstance(exc, StopIteration)
    return channels, out, truncated, custom


def _records_sqlite(files: list[Path]) -> tuple[dict[int, tuple[str, str, list[Qos]]], list[tuple[int, int, bytes]],
                                                  bool, dict[str, str]]:
    channels: dict[int, tuple[str, str, list[Qos]]] = {}
    out: list[tuple[int, int, bytes]] = []
    for f in files:
        con = sqlite3.connect(str(f))  # (a WAL journal needs write access even to read)
        try:
            cols = {r[1] for r in con.execute("PRAGMA table_info(topics)")}
            qcol = "offered_qos_profiles" if "offered_qos_profiles" in cols else "''"
            for tid, name, typ, qos in con.execute(f"SELECT id, name, type, {qcol} FROM topics"):
                channels[tid] = (name, typ, parse_qos(qos or "[]"))
            out += [(t, ts, bytes(d)) for t, ts, d in
                    con.execute("SELECT topic_id, timestamp, data FROM messages ORDER BY timestamp")]
        finally:
            con.close()
    return channels, out, False, {}


def recover(path: Path) -> Recovered:
    """Rebuild ``path`` as a valid bag from what its files hold (the writer died)."""
    files = sorted(path.glob("*.mcap")) + sorted(path.glob(".staging/*/*.mcap"))  # split parts too
    storage = "mcap"
    if not files:
        files, storage = sorted(path.glob("*.db3")) + sorted(path.glob(".staging/*/*.db3")), "sqlite3"
    if not files:
        raise BagError(f"{path} holds no .mcap or .db3 file to recover")
    reader = _records_mcap if storage == "mcap" else _records_sqlite
    channels, records, truncated, custom = reader(files)
    work = path.with_name(f".{path.name}.recovering")
    if work.exists():
        shutil.rmtree(work)
    work.mkdir()
    tmp = work / path.name  # the new file takes the bag's name, as rosbag2 names it
    w = BagWriter(tmp, storage=storage, custom={**custom, "pliant.recovered": "true"})
    try:
        ok = {cid for cid, (topic, typ, qos) in channels.items() if w.add(topic, typ, qos)}
        for cid, ts, data in sorted(records, key=lambda r: r[1]):
            if cid in ok:
                w.write(channels[cid][0], ts, data)
    finally:
        w.close()
    old = path.with_name(path.name + ".damaged")
    if old.exists():
        shutil.rmtree(old)
    path.rename(old)
    tmp.rename(path)
    work.rmdir()
    topics = {channels[c][0]: (channels[c][1], w.counts.get(channels[c][0], 0)) for c in channels}
    return Recovered(topics=topics, storage=storage, truncated=truncated)


def summary_json(i: BagInfo) -> str:
    return json.dumps({"path": str(i.path), "storage": i.storage, "size_bytes": i.size_bytes,
                       "duration_s": i.duration_s, "start_ns": i.start_ns, "end_ns": i.end_ns, "messages": i.messages,
                       "topics": [vars(t) for t in i.topics], "custom": i.custom}, indent=2)



