"""What a shape-control run leaves behind for figures.

A small .npz written by the node graph (shape_planner) and by the experiment mode alike.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


@dataclass
class ShapeTrace:
    """One run's curves and errors over time, for the figures."""

    label: str
    desired_curve: FloatArray
    boundary_initial: FloatArray
    t: list[float] = field(default_factory=list)
    rms: list[float] = field(default_factory=list)
    boundary_final: FloatArray | None = None
    contacts_final: FloatArray | None = None
    desired_contacts: FloatArray | None = None

    def state(self) -> dict[str, Any]:
        """The trace as named arrays (what ``save`` writes; a checkpoint holds the same)."""
        empty = np.zeros((0, 2))
        return {"label": np.array(self.label), "desired_curve": self.desired_curve,
                "boundary_initial": self.boundary_initial, "t": np.asarray(self.t), "rms": np.asarray(self.rms),
                "boundary_final": self.boundary_final if self.boundary_final is not None else empty,
                "contacts_final": self.contacts_final if self.contacts_final is not None else empty,
                "desired_contacts": self.desired_contacts if self.desired_contacts is not None else empty}

    @classmethod
    def from_state(cls, d: Mapping[str, np.ndarray]) -> ShapeTrace:
        """The trace a :meth:`state` (or a saved file's arrays) describes."""
        return cls(label=str(d["label"]), desired_curve=d["desired_curve"],
                   boundary_initial=d["boundary_initial"], t=np.asarray(d["t"]).tolist(),
                   rms=np.asarray(d["rms"]).tolist(), boundary_final=d["boundary_final"],
                   contacts_final=d["contacts_final"], desired_contacts=d["desired_contacts"])

    def save(self, path: Path) -> Path:
        """Write the trace to ``path`` (.npz, folders made); returns it."""
        path.parent.mkdir(parents=True, exist_ok=True)
        np.savez(path, **self.state())
        return path

    @classmethod
    def load(cls, path: Path) -> ShapeTrace:
        """The trace saved at ``path``."""
        with np.load(path) as d:
            return cls.from_state({k: d[k] for k in d.files})
