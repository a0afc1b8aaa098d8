"""``bag reindex``: make a bag readable again without losing anything.

- A healthy bag is left alone (and said so).
- Complete storage files without (or with a wrong) ``metadata.yaml`` — a bag copied without
  it, or the parts of a split bag — get a new ``metadata.yaml`` rebuilt from the files, as
  ``ros2 bag reindex`` does; a wrong one is kept beside it as ``metadata.yaml.old``.
- Damaged files (a writer killed mid-chunk, a corrupted sqlite3 page) are read for every
  complete message of every topic — installed type or not, with the definition the file
  stores — and written as a new bag; the damaged originals are moved aside to
  ``BAG.damaged`` (a fresh name if that exists) and never deleted or overwritten. For a bare
  damaged file the new bag is ``FILE-stem.recovered`` beside it.

What could not be kept (an incomplete tail, unreadable rows, a topic with neither an
installed type nor a stored definition) is named in the result, and ``bag reindex`` then
exits with status 1.
"""

from __future__ import annotations

import shutil
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml
from rosbags.rosbag2.metadata import parse_qos

from pliant_bag.errors import BagError
from pliant_bag.reader import ZSTD_MAGIC, Bag, zstd_decompress
from pliant_bag.storage import CUSTOM_SIDECAR, FileScan, Salvage, Topic, bag_files, metadata, salvage, scan, storage_of
from pliant_bag.types import normalize_type
from pliant_bag.writer import BagWriter


@dataclass
class ReindexResult:
    action: str  # "healthy", "metadata" (metadata.yaml rebuilt) or "recovered" (a new bag written)
    path: Path  # the readable bag
    storage: str
    topics: dict[str, tuple[str, int]] = field(default_factory=dict)  # topic → (type, messages)
    moved_aside: Path | None = None  # where the damaged originals now are
    lost: list[str] = field(default_factory=list)  # what could not be kept, in words
    notes: list[str] = field(default_factory=list)  # what was damaged without a loss

    def render(self, asked: Path) -> str:
        head = {"healthy": f"{asked} is a healthy bag: nothing to do (nothing changed)",
                "metadata": f"rebuilt {self.path / 'metadata.yaml'} from its {self.storage} files",
                "recovered": f"recovered {asked} into {self.path} ({self.storage})"}[self.action]
        lines = [head]
        if self.moved_aside is not None:
            lines.append(f"  the damaged original is kept, untouched, in {self.moved_aside}")
        for topic, (typ, n) in sorted(self.topics.items()):
            lines.append(f"  {topic} [{typ}]: {n} messages")
        for what in self.notes:
            lines.append(f"  note: {what}")
        for what in self.lost:
            lines.append(f"  NOT KEPT: {what}")
        return "\n".join(lines)


def fresh(path: Path) -> Path:
    """``path`` if free, else ``path.2``, ``path.3``, … (nothing is ever overwritten)."""
    if not path.exists() and not path.is_symlink():
        return path
    k = 2
    while (cand := path.with_name(f"{path.name}.{k}")).exists():
        k += 1
    return cand


def _old_metadata(directory: Path) -> dict[str, Any] | None:
    try:
        meta = yaml.safe_load((directory / "metadata.yaml").read_text(encoding="utf-8"))
        return dict(meta["rosbag2_bagfile_information"])
    except (OSError, yaml.YAMLError, KeyError, TypeError):
        return None


def _custom(directory: Path | None, scans: list[FileScan]) -> dict[str, str]:
    """The bag's custom metadata: metadata.yaml's, else the writer's sidecar, else the MCAP's."""
    out: dict[str, str] = {}
    for s in scans:
        out.update(s.custom)
    if directory is not None:
        try:
            side = yaml.safe_load((directory / CUSTOM_SIDECAR).read_text(encoding="utf-8")) or {}
            out.update({str(k): str(v) for k, v in side.items()})
        except (OSError, yaml.YAMLError, AttributeError):
            pass
        old = _old_metadata(directory)
        if old and old.get("custom_data"):
            out.update({str(k): str(v) for k, v in old["custom_data"].items()})
    return out


def _healthy(directory: Path, files: list[Path], scans: list[FileScan]) -> bool:
    old = _old_metadata(directory)
    if old is None or [Path(p).name for p in old.get("relative_file_paths") or []] != [f.name for f in files]:
        return False
    want: dict[str, int] = {}
    for s in scans:
        for t, n in s.counts.items():
            want[t] = want.get(t, 0) + n
    have: dict[str, int] = {}
    for t in old.get("topics_with_message_count") or []:
        name = t["topic_metadata"]["name"]
        have[name] = have.get(name, 0) + int(t.get("message_count", 0))
    if {k: v for k, v in have.items() if v} != {k: v for k, v in want.items() if v}:
        return False
    try:
        Bag(directory).close()
    except BagError:
        return False
    return True


def reindex(path: Path) -> ReindexResult:
    path = Path(path)
    if not path.exists():
        raise BagError(f"no bag at {path}")
    if path.is_file():
        storage_of(path)
        files, directory = [path], None
    else:
        files, directory = bag_files(path), path
        files += sorted(p for p in path.glob(".staging/*/*") if p.suffix in (".mcap", ".db3"))  # split parts
    if not files:
        raise BagError(f"{path} holds no .mcap or .db3 file: nothing to reindex")
    storage = storage_of(files[0])
    scans = [scan(f) for f in files]
    complete = all(s.complete for s in scans) and all(f.parent == (directory or path.parent) for f in files)
    if complete and (directory is None or _healthy(directory, files, scans)):
        return ReindexResult("healthy", path, storage, _topics(scans))
    if complete and directory is not None:
        old = _old_metadata(directory)
        comp = (str(old.get("compression_format", "")), str(old.get("compression_mode", ""))) if old else ("", "")
        meta = metadata(scans, storage=storage, custom=_custom(directory, scans), compression=comp)
        if (directory / "metadata.yaml").exists():
            (directory / "metadata.yaml").rename(fresh(directory / "metadata.yaml.old"))
        tmp = directory / ".metadata.yaml.tmp"
        tmp.write_text(yaml.safe_dump(meta, sort_keys=False), encoding="utf-8")
        tmp.replace(directory / "metadata.yaml")
        (directory / CUSTOM_SIDECAR).unlink(missing_ok=True)
        return ReindexResult("metadata", path, storage, _topics(scans))
    return _recover(path, directory, files, storage, scans)


def _topics(scans: list[FileScan]) -> dict[str, tuple[str, int]]:
    out: dict[str, tuple[str, int]] = {}
    for s in scans:
        for name, t in s.topics.items():
            out[name] = (t.type, out.get(name, (t.type, 0))[1] + s.counts.get(name, 0))
    return out


def _definition(topic: Topic, defs: dict[str, tuple[str, str]]) -> tuple[str, str] | None:
    t = normalize_type(topic.type)
    if t in defs:
        return defs[t]
    if t.endswith("_Event") and t[: -len("_Event")] in defs:
        return defs[t[: -len("_Event")]]
    return None


def _recover(path: Path, directory: Path | None, files: list[Path], storage: str,
             scans: list[FileScan]) -> ReindexResult:
    custom = _custom(directory, scans)
    custom["pliant.recovered"] = "true"
    old = _old_metadata(directory) if directory is not None else None
    if directory is not None:
        work_root = path.with_name(f".{path.name}.reindexing")
        if work_root.exists():  # our own output of an interrupted reindex, never an original
            shutil.rmtree(work_root)
        work_root.mkdir()
        out = work_root / path.name
    else:
        work_root, out = None, fresh(path.with_name(f"{path.stem}.recovered"))
    writer = BagWriter(out, storage=storage, custom=custom)
    lost: list[str] = []
    notes: list[str] = []
    refused: dict[str, int] = {}
    kept: dict[str, str] = {}
    try:
        for f in files:
            found = Salvage(FileScan(f, storage))
            for topic, ts, data in salvage(f, found):
                if topic not in kept and topic not in refused:
                    t = found.scan.topics[topic]
                    if old:
                        t = _with_old_qos(t, old)
                    if _add(writer, t, found.scan.definitions):
                        kept[topic] = t.type
                    else:
                        refused[topic] = 0
                if topic in refused:
                    refused[topic] += 1
                    continue
                if data[:4] == ZSTD_MAGIC:  # message-compressed bag: stored uncompressed now
                    data = zstd_decompress(data)
                writer.write(topic, ts, data)
            for name, t in found.scan.topics.items():  # topics without messages keep their row
                if name not in kept and name not in refused:
                    if _add(writer, t, found.scan.definitions):
                        kept[name] = t.type
            if found.scan.data_lost:
                lost.append(found.scan.problem)
            elif found.scan.problem:
                notes.append(found.scan.problem)
    finally:
        writer.close()
    if not kept and not refused and lost:  # nothing readable: leave the original exactly where it is
        shutil.rmtree(work_root if work_root is not None else out, ignore_errors=True)
        raise BagError(f"nothing could be read from {path} ({'; '.join(lost)}); it is left as it was")
    for topic, n in sorted(refused.items()):
        lost.append(f"{topic}: {n} messages (its type is not installed here and the bag stores no usable "
                    f"definition for it)")
    moved = None
    if directory is not None and work_root is not None:
        moved = fresh(path.with_name(path.name + ".damaged"))
        path.rename(moved)
        out.rename(path)
        work_root.rmdir()
        out = path
    topics = {t: (typ, writer.counts.get(t, 0)) for t, typ in kept.items()}
    return ReindexResult("recovered", out, storage, topics, moved, lost, notes)


def _with_old_qos(t: Topic, old: dict[str, Any]) -> Topic:
    if t.qos:
        return t
    for e in old.get("topics_with_message_count") or []:
        tm = e["topic_metadata"]
        if tm.get("name") == t.name:
            return Topic(t.name, t.type, t.serialization_format, tm.get("offered_qos_profiles", ""),
                         t.type_hash or tm.get("type_description_hash", ""))
    return t


def _add(writer: BagWriter, t: Topic, defs: dict[str, tuple[str, str]]) -> bool:
    qos = parse_qos(t.qos or [])
    if normalize_type(t.type) in writer.store.fielddefs:
        return writer.add(t.name, t.type, qos)
    d = _definition(t, defs)
    return d is not None and writer.add(t.name, t.type, qos, msgdef=d[1], rihs01=t.type_hash or None)
