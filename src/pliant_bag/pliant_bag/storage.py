"""What a bag's storage files hold, read without ``metadata.yaml`` (MCAP and sqlite3).

:func:`scan` indexes one file (topics, counts, times, stored definitions, whether it is
complete) — what ``metadata.yaml`` is rebuilt from, and how a bare ``.mcap`` / ``.db3`` is
read. :func:`salvage` yields every complete message of a damaged file: an MCAP stream up to
its last complete record, every readable row of a sqlite3 database (a corrupted page loses
only its own rows).
"""

from __future__ import annotations

import re
import shutil
import sqlite3
import tempfile
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml
from rosbags.rosbag2.metadata import dump_qos_v9, parse_qos

from pliant_bag.errors import BagError
from pliant_bag.types import normalize_type

SUFFIXES = {".mcap": "mcap", ".db3": "sqlite3"}
CUSTOM_SIDECAR = "custom_data.yaml"  # the writer's custom data while it writes (a crash keeps it)


@dataclass
class Topic:
    name: str
    type: str
    serialization_format: str = "cdr"
    qos: Any = ""  # as stored: a YAML string (metadata ≤ v8, MCAP, sqlite3) or a list (v9)
    type_hash: str = ""

    def metadata(self) -> dict[str, Any]:
        return {"name": self.name, "type": self.type, "serialization_format": self.serialization_format,
                "offered_qos_profiles": dump_qos_v9(parse_qos(self.qos or [])),
                "type_description_hash": self.type_hash}


@dataclass
class FileScan:
    path: Path
    storage: str
    topics: dict[str, Topic] = field(default_factory=dict)
    counts: dict[str, int] = field(default_factory=dict)
    start_ns: int | None = None
    end_ns: int | None = None
    definitions: dict[str, tuple[str, str]] = field(default_factory=dict)  # type → (format, text)
    custom: dict[str, str] = field(default_factory=dict)
    complete: bool = True  # whole as its writer closed it
    problem: str = ""
    data_lost: bool = False  # messages were lost (an incomplete tail, unreadable rows, a rolled-back transaction)

    @property
    def messages(self) -> int:
        return sum(self.counts.values())

    def see(self, topic: str, ts: int) -> None:
        self.counts[topic] = self.counts.get(topic, 0) + 1
        self.start_ns = ts if self.start_ns is None else min(self.start_ns, ts)
        self.end_ns = ts if self.end_ns is None else max(self.end_ns, ts)


def storage_of(path: Path) -> str:
    try:
        return SUFFIXES[path.suffix]
    except KeyError:
        raise BagError(f"{path}: not a bag file (a bag file ends in .mcap or .db3)") from None


def _natural(p: Path) -> tuple[Any, ...]:
    return tuple(int(t) if t.isdigit() else t for t in re.split(r"(\d+)", p.name))


def bag_files(directory: Path) -> list[Path]:
    """The storage files of a bag directory in split order (``x_2`` before ``x_10``)."""
    files = [p for p in directory.iterdir() if p.is_file() and p.suffix in SUFFIXES]
    kinds = {p.suffix for p in files}
    if len(kinds) > 1:
        raise BagError(f"{directory} holds both .mcap and .db3 files: one bag has one storage")
    return sorted(files, key=_natural)


def scan(path: Path) -> FileScan:
    kind = storage_of(path)
    return _scan_mcap(path) if kind == "mcap" else _scan_sqlite(path)


# ------------------------------------------------------------------------------------ MCAP
def _mcap_definitions(schemas: dict[int, Any]) -> dict[str, tuple[str, str]]:
    out: dict[str, tuple[str, str]] = {}
    for s in schemas.values():
        if s.name:
            out[normalize_type(s.name)] = (s.encoding, bytes(s.data).decode("utf-8", "replace"))
    return out


def _mcap_topic(channel: Any, schemas: dict[int, Any]) -> Topic:
    schema = schemas.get(channel.schema_id)
    md = dict(channel.metadata)
    return Topic(channel.topic, normalize_type(schema.name) if schema else "", channel.message_encoding or "cdr",
                 md.get("offered_qos_profiles", ""), md.get("topic_type_hash", ""))


def _rosbag2_custom(record: Any) -> dict[str, str]:
    try:
        meta = yaml.safe_load(record.metadata.get("serialized_metadata", "")) or {}
    except yaml.YAMLError:
        return {}
    return {str(k): str(v) for k, v in (meta.get("custom_data") or {}).items()}


def _scan_mcap(path: Path) -> FileScan:
    from mcap.reader import make_reader

    out = FileScan(path, "mcap")
    try:
        with path.open("rb") as fh:
            reader = make_reader(fh)
            summary = reader.get_summary()
            if summary is not None and summary.statistics is not None:
                for cid, ch in summary.channels.items():
                    out.topics.setdefault(ch.topic, _mcap_topic(ch, summary.schemas))
                    n = summary.statistics.channel_message_counts.get(cid, 0)
                    out.counts[ch.topic] = out.counts.get(ch.topic, 0) + n
                out.definitions = _mcap_definitions(summary.schemas)
                if summary.statistics.message_count:
                    out.start_ns = summary.statistics.message_start_time
                    out.end_ns = summary.statistics.message_end_time
                for m in reader.iter_metadata():
                    if m.name == "rosbag2":
                        out.custom.update(_rosbag2_custom(m))
                return out
    except Exception:  # no footer / summary: read the stream instead
        pass
    for _ in _stream_mcap(path, out):
        pass
    return out


def _stream_mcap(path: Path, scan_into: FileScan) -> Iterator[tuple[str, int, bytes]]:
    """(topic, log time, data) of every complete message; fills ``scan_into`` as it goes."""
    from mcap.records import Channel, DataEnd, Footer, Message, Metadata, Schema
    from mcap.stream_reader import StreamReader

    schemas: dict[int, Any] = {}
    channels: dict[int, Any] = {}
    ended = data_end = False
    with path.open("rb") as fh:
        try:
            for rec in StreamReader(fh, skip_magic=False).records:
                if isinstance(rec, Schema):
                    schemas[rec.id] = rec
                    scan_into.definitions.update(_mcap_definitions({rec.id: rec}))
                elif isinstance(rec, Channel):
                    channels[rec.id] = rec
                    scan_into.topics.setdefault(rec.topic, _mcap_topic(rec, schemas))
                elif isinstance(rec, Message):
                    ch = channels.get(rec.channel_id)
                    if ch is None:
                        continue
                    scan_into.see(ch.topic, rec.log_time)
                    yield ch.topic, rec.log_time, bytes(rec.data)
                elif isinstance(rec, Metadata) and rec.name == "rosbag2":
                    scan_into.custom.update(_rosbag2_custom(rec))
                elif isinstance(rec, DataEnd):
                    data_end = True
                elif isinstance(rec, Footer):
                    ended = True
        except Exception as exc:  # a truncated or corrupted tail ends the stream here
            scan_into.problem = (f"{path.name}: {str(exc) or type(exc).__name__} after {scan_into.messages} "
                                 f"complete messages")
    if not ended:
        scan_into.complete = False
        scan_into.problem = scan_into.problem or f"{path.name}: ends without its footer (the writer did not close it)"
        if data_end:
            scan_into.problem += " (its data section is whole: no message lost)"
        else:
            scan_into.data_lost = True
            scan_into.problem += "; a message being written when it ended is lost"


# ------------------------------------------------------------------------------------ sqlite3
class _Sqlite:
    """A connection that never changes the file: a database with a journal left by a killed
    writer (``-journal``, or a non-empty ``-wal``) is copied with it to a temporary
    directory, where SQLite rolls back (or replays) to the last commit as it would on open;
    any other is opened read-only (immutable where its log cannot be written)."""

    def __init__(self, path: Path) -> None:
        self.tmp: Path | None = None
        journals = [Path(f"{path}{s}") for s in ("-journal", "-wal", "-shm")]
        hot = journals[0].exists() or (journals[1].exists() and journals[1].stat().st_size > 0)
        if hot:
            self.tmp = Path(tempfile.mkdtemp(prefix="pliant-sqlite-"))
            for src in [path, *journals]:
                if src.exists():
                    shutil.copyfile(src, self.tmp / src.name)
            self.con = sqlite3.connect(str(self.tmp / path.name))
            return
        if _wal_mode(path):
            # A WAL database with no log to replay: read-only SQLite would still create
            # -shm/-wal beside it (and leave them); nothing can change it, so immutable.
            self.con = sqlite3.connect(f"file:{path}?immutable=1", uri=True)
            return
        try:
            self.con = sqlite3.connect(f"file:{path}?mode=ro", uri=True)
            self.con.execute("SELECT count(*) FROM sqlite_master").fetchone()
        except sqlite3.DatabaseError:
            self.con = sqlite3.connect(f"file:{path}?immutable=1", uri=True)

    def close(self) -> None:
        self.con.close()
        if self.tmp is not None:
            shutil.rmtree(self.tmp, ignore_errors=True)


def _wal_mode(path: Path) -> bool:
    """Whether the database header says write-ahead logging (read/write versions 2)."""
    with open(path, "rb") as fh:
        head = fh.read(20)
    return len(head) == 20 and head.startswith(b"SQLite format 3\0") and head[18:20] == b"\x02\x02"


def _connect(path: Path) -> _Sqlite:
    return _Sqlite(path)


def _sqlite_topics(con: sqlite3.Connection) -> dict[int, Topic]:
    cols = {r[1] for r in con.execute("PRAGMA table_info(topics)")}
    q = "offered_qos_profiles" if "offered_qos_profiles" in cols else "''"
    h = "type_description_hash" if "type_description_hash" in cols else "''"
    s = "serialization_format" if "serialization_format" in cols else "'cdr'"
    return {tid: Topic(name, normalize_type(typ), fmt or "cdr", qos or "", hsh or "")
            for tid, name, typ, fmt, qos, hsh in con.execute(f"SELECT id, name, type, {s}, {q}, {h} FROM topics")}


def _sqlite_definitions(con: sqlite3.Connection) -> dict[str, tuple[str, str]]:
    try:
        rows = con.execute("SELECT topic_type, encoding, encoded_message_definition FROM message_definitions")
        return {normalize_type(t): (e, d) for t, e, d in rows}
    except sqlite3.DatabaseError:
        return {}


def _scan_sqlite(path: Path) -> FileScan:
    out = FileScan(path, "sqlite3")
    try:
        db = _connect(path)
    except sqlite3.DatabaseError as exc:
        out.complete, out.problem = False, f"{path.name}: {exc}"
        return out
    con = db.con
    if db.tmp is not None:
        out.complete, out.data_lost = False, True
        out.problem = (f"{path.name}: its writer died in a transaction (a journal is left): what it wrote after "
                       f"its last commit is lost")
    try:
        try:
            ok = con.execute("PRAGMA quick_check").fetchone()[0] == "ok"
        except sqlite3.DatabaseError as exc:
            ok, out.problem = False, f"{path.name}: {exc}"
        try:
            topics = _sqlite_topics(con)
        except sqlite3.DatabaseError as exc:
            out.complete, out.problem = False, f"{path.name}: its topics table is unreadable ({exc})"
            return out
        out.topics = {t.name: t for t in topics.values()}
        out.definitions = _sqlite_definitions(con)
        if ok:
            for tid, n, lo, hi in con.execute("SELECT topic_id, count(*), min(timestamp), max(timestamp) "
                                              "FROM messages GROUP BY topic_id"):
                if tid in topics:
                    out.counts[topics[tid].name] = n
                    out.start_ns = lo if out.start_ns is None else min(out.start_ns, lo)
                    out.end_ns = hi if out.end_ns is None else max(out.end_ns, hi)
            for t in out.topics:
                out.counts.setdefault(t, 0)
            return out
        out.complete = False
        out.problem = out.problem or f"{path.name}: the database fails its integrity check"
        lost: list[tuple[int, int]] = []
        for tid, ts, _ in _sqlite_rows(con, lost):
            if tid in topics:
                out.see(topics[tid].name, ts)
        if lost:
            out.problem += f"; {len(lost)} unreadable row range(s)"
        return out
    finally:
        db.close()


def _sqlite_rows(con: sqlite3.Connection, lost: list[tuple[int, int]]) -> Iterator[tuple[int, int, bytes]]:
    """Every readable (topic_id, timestamp, data) row in id order; ``lost`` gets the id ranges
    that could not be read."""
    sql = "SELECT id, topic_id, timestamp, data FROM messages WHERE id BETWEEN ? AND ? ORDER BY id"
    try:
        top = con.execute("SELECT max(id) FROM messages").fetchone()[0] or 0
        bounded = True
    except sqlite3.DatabaseError:
        top, bounded = 0, False

    def block(lo: int, hi: int) -> list[tuple[int, int, int, bytes]]:
        try:
            return [(i, t, ts, bytes(d)) for i, t, ts, d in con.execute(sql, (lo, hi))]
        except sqlite3.DatabaseError:
            if lo == hi:
                lost.append((lo, hi))
                return []
            mid = (lo + hi) // 2
            return block(lo, mid) + block(mid + 1, hi)

    step, lo, empty = 1024, 1, 0
    while (lo <= top) if bounded else (empty < 64):
        rows = block(lo, lo + step - 1)
        empty = 0 if rows else empty + 1
        for _, tid, ts, data in rows:
            yield tid, ts, data
        lo += step
    # adjacent lost ids are one range
    lost[:] = _merge(lost)


def _merge(ranges: Sequence[tuple[int, int]]) -> list[tuple[int, int]]:
    out: list[tuple[int, int]] = []
    for lo, hi in sorted(ranges):
        if out and lo <= out[-1][1] + 1:
            out[-1] = (out[-1][0], max(hi, out[-1][1]))
        else:
            out.append((lo, hi))
    return out


# ------------------------------------------------------------------------------------ salvage
@dataclass
class Salvage:
    """What :func:`salvage` found: topics and definitions as the file stored them, and what it
    could not read (an incomplete tail, unreadable sqlite3 row ids)."""

    scan: FileScan
    lost_rows: list[tuple[int, int]] = field(default_factory=list)


def salvage(path: Path, into: Salvage) -> Iterator[tuple[str, int, bytes]]:
    """(topic, timestamp ns, data) of every complete message of a possibly damaged file, in the
    file's order; ``into`` collects the file's topics, definitions and losses."""
    if storage_of(path) == "mcap":
        yield from _stream_mcap(path, into.scan)
        return
    try:
        db = _connect(path)
    except sqlite3.DatabaseError as exc:
        into.scan.complete, into.scan.data_lost, into.scan.problem = False, True, f"{path.name}: {exc}"
        return
    con = db.con
    try:
        topics = _sqlite_topics(con)
    except sqlite3.DatabaseError as exc:
        db.close()
        into.scan.complete, into.scan.data_lost = False, True
        into.scan.problem = f"{path.name}: its topics table is unreadable ({exc})"
        return
    try:
        into.scan.topics = {t.name: t for t in topics.values()}
        into.scan.definitions = _sqlite_definitions(con)
        try:
            into.scan.complete = con.execute("PRAGMA quick_check").fetchone()[0] == "ok" and db.tmp is None
        except sqlite3.DatabaseError:
            into.scan.complete = False
        if db.tmp is not None:
            into.scan.data_lost = True
            into.scan.problem = (f"{path.name}: its writer died in a transaction: what it wrote after its last "
                                 f"commit is lost")
        for tid, ts, data in _sqlite_rows(con, into.lost_rows):
            if tid in topics:
                into.scan.see(topics[tid].name, ts)
                yield topics[tid].name, ts, data
        if into.lost_rows:
            n = sum(hi - lo + 1 for lo, hi in into.lost_rows)
            into.scan.complete, into.scan.data_lost = False, True
            into.scan.problem = f"{path.name}: {n} message row(s) unreadable (ids {into.lost_rows[:5]})"
    finally:
        db.close()


# ------------------------------------------------------------------------------------ metadata
def metadata(scans: Sequence[FileScan], *, storage: str, custom: dict[str, str] | None = None,
             compression: tuple[str, str] = ("", "")) -> dict[str, Any]:
    """A rosbag2 ``metadata.yaml`` (version 9) for these files, as ``ros2 bag reindex`` writes it."""
    topics: dict[str, Topic] = {}
    counts: dict[str, int] = {}
    for s in scans:
        for name, t in s.topics.items():
            topics.setdefault(name, t)
            counts[name] = counts.get(name, 0) + s.counts.get(name, 0)
    starts = [s.start_ns for s in scans if s.start_ns is not None]
    ends = [s.end_ns for s in scans if s.end_ns is not None]
    start = min(starts) if starts else 0
    return {"rosbag2_bagfile_information": {
        "version": 9, "storage_identifier": storage,
        "duration": {"nanoseconds": (max(ends) - start) if ends else 0},
        "starting_time": {"nanoseconds_since_epoch": start},
        "message_count": sum(counts.values()),
        "topics_with_message_count": [{"topic_metadata": t.metadata(), "message_count": counts[n]}
                                      for n, t in sorted(topics.items())],
        "compression_format": compression[0], "compression_mode": compression[1],
        "relative_file_paths": [s.path.name for s in scans],
        "files": [{"path": s.path.name,
                   "starting_time": {"nanoseconds_since_epoch": s.start_ns or 0},
                   "duration": {"nanoseconds": (s.end_ns or 0) - (s.start_ns or 0)},
                   "message_count": s.messages} for s in scans],
        "custom_data": dict(custom or {}), "ros_distro": "jazzy"}}
