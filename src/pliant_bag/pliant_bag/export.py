"""``bag export``: fields of one topic to CSV or NumPy ``.npz``, one row per message.

A field is dotted (``header.stamp.sec``, ``poses[0].position.x``); a message-valued field is
expanded into all of its leaves, an array into one column per element, strings are kept as
text (quoted in CSV, unicode arrays in NPZ); constants are left out. With no field, every
leaf of the message is exported. Where messages differ in size (a variable-length array,
a service event with or without its request), the columns are the union over the topic's
messages and a message without an element leaves its cells empty (NaN in a numeric NPZ
column). Types not installed here decode with the definitions the bag stores.
"""

from __future__ import annotations

import csv
import dataclasses
import re
import zipfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from pliant_bag.errors import BagError
from pliant_bag.reader import Bag
from pliant_core.errors import ConfigError

Scalar = bool | int | float | str


def field_value(msg: Any, dotted: str) -> Any:
    """``header.stamp.sec`` → the value; ``poses[0].position.x`` indexes sequences."""
    value = msg
    for part in dotted.split("."):
        m = re.fullmatch(r"([A-Za-z_]\w*)((?:\[\d+\])*)", part)
        if not m or not hasattr(value, m.group(1)) or m.group(1).startswith("__"):
            names = [f.name for f in dataclasses.fields(value)] if dataclasses.is_dataclass(value) else []
            raise BagError(f"field {dotted!r}: {type(value).__name__} has no {part!r}"
                           + (f" (it has {', '.join(names)})" if names else ""))
        value = getattr(value, m.group(1))
        for idx in re.findall(r"\[(\d+)\]", m.group(2)):
            try:
                value = value[int(idx)]
            except (IndexError, TypeError):
                raise BagError(f"field {dotted!r}: index {idx} is out of range") from None
    return value


def leaves(value: Any, name: str) -> list[tuple[str, Scalar]]:
    """(column, scalar) for every leaf under ``value``."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        out: list[tuple[str, Scalar]] = []
        for f in dataclasses.fields(value):
            if not f.name.startswith("__") and not f.name.isupper():  # constants are UPPER_CASE in ROS
                out += leaves(getattr(value, f.name), f"{name}.{f.name}" if name else f.name)
        return out
    if isinstance(value, np.ndarray):
        return [(f"{name}[{i}]", v.item()) for i, v in enumerate(value.ravel())]
    if isinstance(value, (list, tuple)):
        return [leaf for i, v in enumerate(value) for leaf in leaves(v, f"{name}[{i}]")]
    if isinstance(value, np.generic):
        return [(name, value.item())]
    if isinstance(value, (bool, int, float, str)):
        return [(name, value)]
    if isinstance(value, bytes):
        return [(name, value.hex())]
    raise BagError(f"field {name!r}: cannot export a {type(value).__name__}")


def export(path: Path, topic: str, fields: Sequence[str], out: Path) -> int:
    """Write ``t_s`` (bag time, s), ``t_ns`` and the chosen fields of every message of
    ``topic`` to ``out`` (.csv or .npz by suffix); returns the number of rows."""
    if out.suffix not in (".csv", ".npz"):
        raise ConfigError(f"export file must end in .csv or .npz, got {out.name}")
    rows: list[dict[str, Scalar]] = []
    columns: dict[str, None] = {"t_s": None, "t_ns": None}  # ordered union of the messages' columns
    with Bag(path) as bag:
        conns = bag.select([topic])
        for conn, ts, data in bag.messages([topic]):
            msg = bag.decode(conn, data)
            row: dict[str, Scalar] = {"t_s": ts * 1e-9, "t_ns": ts}
            for f in fields or [""]:
                row.update(leaves(field_value(msg, f) if f else msg, f))
            columns.update(dict.fromkeys(row))
            rows.append(row)
        if not rows:
            raise BagError(f"{topic} [{conns[0].msgtype}] has no messages in {path}")
    out.parent.mkdir(parents=True, exist_ok=True)
    if out.suffix == ".csv":
        with out.open("w", newline="", encoding="utf-8") as fh:
            w = csv.writer(fh)
            w.writerow(columns)
            w.writerows([r.get(c, "") for c in columns] for r in rows)
    else:
        _write_npz(out, {c: _column([r.get(c) for r in rows]) for c in columns})
    return len(rows)


def _column(values: list[Scalar | None]) -> np.ndarray:
    if any(isinstance(v, str) for v in values):
        return np.asarray(["" if v is None else str(v) for v in values], dtype=str)
    if any(v is None for v in values):
        return np.asarray([np.nan if v is None else float(v) for v in values], dtype=float)
    return np.asarray(values)


def _write_npz(out: Path, arrays: dict[str, np.ndarray]) -> None:
    """``np.savez`` without its keyword clash (a field may be called ``file``)."""
    with zipfile.ZipFile(out, "w", zipfile.ZIP_STORED) as zf:
        for name, arr in arrays.items():
            with zf.open(f"{name}.npy", "w", force_zip64=True) as fh:
                np.lib.format.write_array(fh, arr, allow_pickle=False)
