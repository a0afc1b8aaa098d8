"""Writing rosbag2 bags (MCAP or sqlite3, optionally split and zstd-compressed), raw CDR in.

A bag being written survives a crash of its writer as far as the format allows: sqlite3
commits every ``FLUSH_EVERY`` messages (and on :meth:`BagWriter.flush`), MCAP writes each
chunk as it fills, and the custom metadata sits in ``custom_data.yaml`` beside the files
until ``metadata.yaml`` takes it at close — ``bag reindex`` finds it there after a crash.
"""

from __future__ import annotations

import shutil
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import yaml
from rosbags.interfaces import Connection, Qos
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.rosbag2.enums import CompressionFormat, CompressionMode

from pliant_bag.errors import BagError
from pliant_bag.storage import CUSTOM_SIDECAR
from pliant_bag.types import bag_store, normalize_type, typestore
from pliant_core.errors import ConfigError

STORAGES = {"mcap": StoragePlugin.MCAP, "sqlite3": StoragePlugin.SQLITE3}
FLUSH_EVERY = 1000  # messages between sqlite3 commits (the recorder also flushes every second)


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
        self.topics: dict[str, tuple[str, list[Qos], str | None, str | None]] = {}
        self.files: list[str] = []
        self.part_meta: list[dict[str, Any]] = []
        self.counts: dict[str, int] = {}
        self.unflushed = 0
        self.store = typestore()
        if self.split:
            (path / ".staging").mkdir(parents=True)
        self._open_part()
        self._write_sidecar()

    def _part_dir(self) -> Path:
        return self.path / ".staging" / f"{self.path.name}_{len(self.files)}" if self.split else self.path

    def _open_part(self) -> None:
        self.writer = Writer(self._part_dir(), version=9, storage_plugin=STORAGES[self.storage])
        if self.compression == "zstd":
            self.writer.set_compression(CompressionMode.MESSAGE, CompressionFormat.ZSTD)
        self.writer.open()
        self.connections: dict[str, Connection] = {}
        for topic, (msgtype, qos, msgdef, rihs01) in self.topics.items():
            self.connections[topic] = self._connect(topic, msgtype, qos, msgdef, rihs01)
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

    def _connect(self, topic: str, msgtype: str, qos: list[Qos], msgdef: str | None,
                 rihs01: str | None) -> Connection:
        if msgdef is not None and rihs01:
            return self.writer.add_connection(topic, msgtype, msgdef=msgdef, rihs01=rihs01,
                                              offered_qos_profiles=qos)
        return self.writer.add_connection(topic, msgtype, typestore=self.store, offered_qos_profiles=qos)

    def add(self, topic: str, msgtype: str, qos: Sequence[Qos] = (), *, msgdef: str | None = None,
            rihs01: str | None = None) -> bool:
        """Register a topic. A type the installed typestore lacks needs its definition
        (``msgdef``, ros2msg text as bags store it) and its hash (``rihs01``, computed from
        the definition when not given); without a usable definition it is refused: False,
        nothing written."""
        if topic in self.connections:
            return True
        msgtype = normalize_type(msgtype)
        if msgtype not in self.store.fielddefs:
            if msgdef is None:
                return False
            if not rihs01:  # older bags store no hash: compute it from the definition
                store, failed = bag_store({msgtype: ("ros2msg", msgdef)})
                if msgtype in failed:
                    return False
                rihs01 = store.hash_rihs01(msgtype)
        self.topics[topic] = (msgtype, list(qos), msgdef, rihs01)
        self.connections[topic] = self._connect(topic, msgtype, list(qos), msgdef, rihs01)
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
        self._write_sidecar()

    def _write_sidecar(self) -> None:
        """The custom metadata where ``bag reindex`` finds it if this process dies (written
        to a temporary name and renamed, so a crash never leaves half a file)."""
        tmp = self.path / f".{CUSTOM_SIDECAR}.tmp"
        tmp.write_text(yaml.safe_dump(dict(self.custom)), encoding="utf-8")
        tmp.replace(self.path / CUSTOM_SIDECAR)

    def close(self) -> None:
        self._close_part()
        if self.split:
            (self.path / ".staging").rmdir()
            self._write_split_metadata()
        (self.path / CUSTOM_SIDECAR).unlink(missing_ok=True)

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
