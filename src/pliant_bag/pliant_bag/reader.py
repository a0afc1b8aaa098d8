"""Reading bags: a rosbag2 directory or a bare ``.mcap`` / ``.db3`` file (as ``ros2 bag``
takes them), messages in time order, decoded with the installed types or, for types not
installed here, with the definitions the bag stores."""

from __future__ import annotations

import heapq
import shutil
import tempfile
import weakref
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import yaml
from rosbags.interfaces import Connection
from rosbags.rosbag2 import Reader
from rosbags.serde import SerdeError
from rosbags.typesys.store import Typestore

from pliant_bag.errors import BagError, BagUnsupported
from pliant_bag.storage import SUFFIXES, bag_files, metadata, scan
from pliant_bag.types import bag_store, normalize_type, typestore

ZSTD_MAGIC = b"\x28\xb5\x2f\xfd"


def _reindex_hint(path: Path) -> str:
    return f"rebuild it with `scripts/pliant bag reindex {path}`"


def _bare_file_view(path: Path) -> Path:
    """A temporary bag directory for one bare storage file: a link to it and the metadata
    ``ros2 bag reindex`` would write (the file is not touched)."""
    s = scan(path)
    if not s.complete:
        raise BagError(f"{path} is damaged ({s.problem}): {_reindex_hint(path)}")
    view = Path(tempfile.mkdtemp(prefix="pliant-bag-view-"))
    (view / path.name).symlink_to(path.resolve())
    meta = metadata([s], storage=s.storage, custom=s.custom)
    (view / "metadata.yaml").write_text(yaml.safe_dump(meta), encoding="utf-8")
    return view


class Bag:
    """An open bag: ``connections``, ``messages()``, ``decode()``; ``close()`` (or ``with``).

    ``store`` holds the installed types plus the bag's stored definitions; ``unknown`` names
    the types that neither provides (their messages can be copied but not decoded)."""

    def __init__(self, path: Path) -> None:
        path = Path(path)
        if not path.exists():
            raise BagError(f"no bag at {path}")
        self.path = path
        self.view: Path | None = None
        if path.is_file():
            if path.suffix not in SUFFIXES:
                raise BagError(f"{path}: a bag is a directory or an .mcap / .db3 file")
            self.view = _bare_file_view(path)
            weakref.finalize(self, shutil.rmtree, self.view, True)
        elif not (path / "metadata.yaml").exists():
            if any(p.suffix in SUFFIXES for p in path.iterdir()):
                raise BagError(f"{path} has no metadata.yaml (its writer did not close it, or it was copied "
                               f"without it): {_reindex_hint(path)}")
            raise BagError(f"{path} is not a bag: no metadata.yaml and no .mcap or .db3 file")
        self.dir = self.view or path
        try:
            self.reader = Reader(self.dir)
            self.reader.open()
        except Exception as exc:  # rosbags raises its own errors per storage and version
            hint = ""
            if "magic" in str(exc).lower() or "malformed" in str(exc).lower() or "truncat" in str(exc).lower():
                hint = f"; the file looks truncated or damaged: {_reindex_hint(path)}"
            if not hint and "not supported" in str(exc):
                raise BagUnsupported(f"cannot read {path}: {exc}") from None
            raise BagError(f"cannot read {path}: {exc}{hint}") from None
        self.metadata = yaml.safe_load((self.dir / "metadata.yaml").read_text(encoding="utf-8"))[
            "rosbag2_bagfile_information"]
        self.storage = str(self.metadata.get("storage_identifier", "?"))
        self.compressed = str(self.metadata.get("compression_mode", "")).lower() == "message"
        self._store: Typestore | None = None
        self.unknown: dict[str, str] = {}

    @property
    def connections(self) -> list[Connection]:
        return list(self.reader.connections)

    @property
    def files(self) -> list[Path]:
        return bag_files(self.dir)

    def definitions(self) -> dict[str, tuple[str, str]]:
        """{type: (format, text)} as stored in the bag's files (MCAP schemas, sqlite3 table);
        a service-event type falls back to its service's entry (rosbag2's sqlite3 keeps it so)."""
        stored: dict[str, tuple[str, str]] = {}
        for c in self.reader.connections:
            if c.msgdef.data:
                fmt = {"MSG": "ros2msg", "IDL": "ros2idl"}.get(c.msgdef.format.name, c.msgdef.format.name)
                stored.setdefault(normalize_type(c.msgtype), (fmt, c.msgdef.data))
        missing = {normalize_type(c.msgtype) for c in self.reader.connections} - set(stored)
        if missing:
            for f in self.files:
                defs = scan(f).definitions
                for t in list(missing):
                    key = t if t in defs else t[: -len("_Event")] if t.endswith("_Event") else t
                    if key in defs:
                        stored[t] = defs[key]
                        missing.discard(t)
        return stored

    @property
    def store(self) -> Typestore:
        if self._store is None:
            self._store, self.unknown = bag_store(self.definitions())
        return self._store

    def decodable(self, msgtype: str) -> bool:
        return normalize_type(msgtype) in self.store.fielddefs

    def decode(self, conn: Connection, data: bytes) -> Any:
        msgtype = normalize_type(conn.msgtype)
        if msgtype not in self.store.fielddefs:
            why = self.unknown.get(msgtype, "not installed and not stored in the bag")
            raise BagError(f"cannot decode {conn.topic} [{conn.msgtype}]: {why}")
        return deserialize(self.store, data, msgtype)

    def select(self, topics: Sequence[str] | None) -> list[Connection]:
        if topics is None:
            return self.connections
        have = {c.topic for c in self.reader.connections}
        missing = set(topics) - have
        if missing:
            raise BagError(f"{self.path} has no topic(s) {sorted(missing)}; it has {sorted(have)}")
        return [c for c in self.reader.connections if c.topic in topics]

    def messages(self, topics: Sequence[str] | None = None, start: int | None = None,
                 stop: int | None = None) -> Iterator[tuple[Connection, int, bytes]]:
        """(connection, timestamp ns, raw CDR) in time order (decompressed)."""
        return read_messages(self.reader, self.select(topics), start, stop)

    def close(self) -> None:
        self.reader.close()
        if self.view is not None:
            shutil.rmtree(self.view, ignore_errors=True)

    def __enter__(self) -> Bag:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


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
    want = {(c.topic, normalize_type(c.msgtype)): c for c in connections}
    compressed = getattr(directory.metadata, "compression_mode", "") == "message"

    def stream(storage: Any) -> Iterator[tuple[Connection, int, bytes]]:
        keys = {x.id: (x.topic, normalize_type(x.msgtype)) for x in storage.connections}
        cmap = {i: want[k] for i, k in keys.items() if k in want}
        conns = [x for x in storage.connections if x.id in cmap]
        if not conns:
            return
        for conn, ts, data in storage.messages(conns, start, stop):
            yield cmap[conn.id], ts, (zstd_decompress(data) if compressed else data)

    yield from heapq.merge(*(stream(s) for s in storages), key=lambda m: m[1])


def zstd_decompress(data: bytes) -> bytes:
    import zstandard

    return bytes(zstandard.ZstdDecompressor().decompress(data))


def decode(conn: Connection, data: bytes) -> Any:
    """Decode with the installed types (a :class:`Bag`'s ``decode`` also knows its own)."""
    return deserialize(typestore(), data, normalize_type(conn.msgtype))


# At most this many bytes after a message's last field are taken for the serializer's junk.
TRAILING_JUNK_MAX = 16


def deserialize(store: Typestore, data: bytes | memoryview, msgtype: str) -> Any:
    """``data`` deserialized as ``msgtype``. rosbags refuses a message with more than 3 bytes
    after its last field; the finger controllers of Pliant up to 2d04cc2 published commands with
    8 junk bytes there (rclpy's serialize_message counts alignment for empty sequences of
    doubles that it does not write), and every ROS 2 reader ignores them. Such a message is
    read without the bytes over (at most ``TRAILING_JUNK_MAX``): cutting bytes from the end
    can only succeed where the fields ended early, so any other error stands."""
    try:
        return store.deserialize_cdr(data, msgtype)
    except SerdeError as first:
        for cut in range(4, TRAILING_JUNK_MAX + 1, 4):
            if len(data) - cut < 4:
                break
            try:
                return store.deserialize_cdr(data[:-cut], msgtype)
            except SerdeError:
                continue
        raise first


def messages(path: Path, topics: Sequence[str] | None = None) -> Iterator[tuple[Connection, int, bytes]]:
    """(connection, timestamp ns, raw bytes) in time order, optionally only ``topics``."""
    with Bag(path) as bag:
        yield from bag.messages(topics)
