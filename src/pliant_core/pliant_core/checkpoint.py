"""A node's state on disk, so that a respawned process carries on its run.

Without it a respawned process started its run over: a restarted shape planner used to
report its run from the restart (initial error 1.8e-6 m instead of 7.1e-3 m, finger travel
1e-4 m instead of 0.34 m).

A checkpoint is one ``.npz`` file of named arrays plus the run id it belongs to. It is written
to a temporary file in the same directory and renamed over the old one, so a process killed
mid-write leaves the previous checkpoint whole (no fsync: it guards against a crashed node,
not a lost machine, and costs nothing in a control process). ``load`` returns ``None`` — with the reason — for a file
that is missing, unreadable or from another run: the node then starts fresh, as before.
"""

from __future__ import annotations

import os
import zipfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

RUN_KEY = "__run_id__"


def save(path: Path, run_id: str, state: Mapping[str, Any]) -> Path:
    """Write ``state`` (name → array-like; names must not start with ``__``) atomically."""
    bad = [k for k in state if k.startswith("__")]
    if bad:
        raise ValueError(f"checkpoint keys may not start with '__': {bad}")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    arrays: dict[str, Any] = {k: np.asarray(v) for k, v in state.items()}
    arrays[RUN_KEY] = np.array(run_id)
    with open(tmp, "wb") as f:
        np.savez(f, **arrays)
    os.replace(tmp, path)
    return path


def load(path: Path, run_id: str) -> tuple[dict[str, np.ndarray] | None, str]:
    """(state, "") for this run's checkpoint, else (None, why not)."""
    path = Path(path)
    if not path.exists():
        return None, "no checkpoint"
    try:
        with np.load(path, allow_pickle=False) as d:
            data = {k: d[k] for k in d.files}
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as exc:
        return None, f"checkpoint {path.name} unreadable ({exc})"
    saved = str(data.pop(RUN_KEY, ""))
    if saved != run_id:
        return None, f"checkpoint {path.name} is from run {saved!r}, not {run_id!r}"
    return data, ""


def path_for(run_dir: str | Path, node_fqn: str) -> Path:
    """``<run_dir>/checkpoints/<fqn with / as .>.npz`` — one file per node of the run."""
    name = node_fqn.strip("/").replace("/", ".") or "node"
    return Path(run_dir) / "checkpoints" / f"{name}.npz"


def sub(state: Mapping[str, Any], prefix: str) -> dict[str, Any]:
    """The entries under ``prefix.`` with the prefix taken off."""
    cut = len(prefix) + 1
    return {k[cut:]: v for k, v in state.items() if k.startswith(prefix + ".")}


def nest(prefix: str, state: Mapping[str, Any]) -> dict[str, Any]:
    """``state`` with each name prefixed ``prefix.`` (one part of a larger checkpoint)."""
    return {f"{prefix}.{k}": v for k, v in state.items()}
