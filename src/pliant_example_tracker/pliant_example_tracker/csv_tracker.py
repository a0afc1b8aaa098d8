"""``example_csv``: a tracker backend that replays tip positions from a CSV file.

It shows everything a backend needs: a class built from the node's parameters, its own
``PARAMS`` (declared by the node as ROS parameters, with ranges and descriptions), the
``TrackerBackend`` Protocol (``needs_truth``, ``sample``, ``close``), and clear errors.

File format: a header line, then ``x_mm,y_mm,z_mm`` per row (one row per sample; an empty
cell is a sample where the tool was not visible).
"""

from __future__ import annotations

import csv
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from pliant_core.errors import ConfigError
from pliant_core.params import Param
from pliant_drivers.interfaces import TrackerSample


class CsvTracker:
    PARAMS: ClassVar[dict[str, Param]] = {
        "csv_file": Param("", "example_csv: CSV of tip positions (x_mm,y_mm,z_mm per row)"),
        "csv_loop": Param(True, "example_csv: start again at the end of the file"),
    }
    needs_truth = False

    def __init__(self, params: Mapping[str, Any]) -> None:
        path = Path(str(params.get("csv_file", "")))
        if not path.is_file():
            raise ConfigError(f"example_csv: csv_file {str(path)!r} is not a file")
        rows: list[list[float]] = []
        with path.open(newline="", encoding="utf-8") as fh:
            for i, row in enumerate(csv.reader(fh)):
                if i == 0:
                    continue
                try:
                    rows.append([float(v) if v.strip() else math.nan for v in row[:3]])
                except ValueError:
                    raise ConfigError(f"example_csv: {path}:{i + 1} is not three numbers: {row}") from None
        if not rows:
            raise ConfigError(f"example_csv: {path} has no samples")
        self.rows = np.asarray(rows, dtype=float) * 1e-3
        self.loop = bool(params.get("csv_loop", True))
        self.frame = 0

    def sample(self, truth: Any) -> TrackerSample:
        k = self.frame % len(self.rows) if self.loop else min(self.frame, len(self.rows) - 1)
        self.frame += 1
        p = self.rows[k]
        if not np.all(np.isfinite(p)):
            return TrackerSample(np.full(3, np.nan), np.full((3, 3), np.nan), False, math.nan, self.frame, "missing")
        return TrackerSample(p.copy(), np.eye(3), True, 0.0, self.frame)

    def close(self) -> None:
        pass
