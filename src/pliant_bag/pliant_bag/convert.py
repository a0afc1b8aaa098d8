"""``bag convert``: copy a bag into a new one, like ``ros2 bag convert`` — MCAP ↔ sqlite3,
zstd message compression on or off, a topic selection — byte for byte, with each topic's
QoS, type hash and definition (types not installed here included) and the custom metadata."""

from __future__ import annotations

import re
from collections.abc import Sequence
from pathlib import Path

from pliant_bag.errors import BagError
from pliant_bag.reader import Bag
from pliant_bag.types import normalize_type
from pliant_bag.writer import BagWriter
from pliant_core.errors import ConfigError


def convert(src: Path, dst: Path, *, storage: str | None = None, compression: str = "none",
            topics: Sequence[str] = (), include: str = "", exclude: str = "",
            progress_every: int = 0) -> dict[str, int]:
    """Write ``dst`` from ``src``; returns {topic: messages written}. ``storage`` defaults to
    the source's."""
    try:
        inc = re.compile(include) if include else None
        exc = re.compile(exclude) if exclude else None
    except re.error as e:
        raise ConfigError(f"convert: include/exclude is not a valid regular expression: {e}") from None
    with Bag(src) as bag:
        conns = [c for c in bag.connections
                 if (not topics or c.topic in topics) and (inc is None or inc.search(c.topic))
                 and not (exc is not None and exc.search(c.topic))]
        missing = set(topics) - {c.topic for c in bag.connections}
        if missing:
            raise BagError(f"{src} has no topic(s) {sorted(missing)}")
        if not conns:
            raise BagError(f"{src}: the selection leaves no topic to convert")
        custom = {str(k): str(v) for k, v in (bag.metadata.get("custom_data") or {}).items()}
        w = BagWriter(dst, storage=storage or bag.storage, compression=compression, custom=custom)
        defs = bag.definitions()
        try:
            for c in conns:
                t = normalize_type(c.msgtype)
                d = defs.get(t)
                qos = list(c.ext.offered_qos_profiles)  # type: ignore[union-attr]
                if t in w.store.fielddefs:
                    ok = w.add(c.topic, t, qos)
                else:
                    ok = d is not None and w.add(c.topic, t, qos, msgdef=d[1], rihs01=c.digest or None)
                if not ok:
                    raise BagError(f"cannot convert {c.topic} [{c.msgtype}]: its type is not installed here and "
                                   f"{src} stores no usable definition for it (leave it out with --exclude)")
            n = 0
            for c, ts, data in bag.messages([c.topic for c in conns]):
                w.write(c.topic, ts, data)
                n += 1
                if progress_every and n % progress_every == 0:
                    print(f"  {n} messages", flush=True)
        finally:
            w.close()
        return dict(w.counts)
