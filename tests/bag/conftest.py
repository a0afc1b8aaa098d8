"""Where the real rosbag2 bags are: ``$PLIANT_REALBAGS``, else ``../shared/realbags`` next
to the project (read-only, as CI sees it)."""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
REAL = Path(os.environ.get("PLIANT_REALBAGS", ROOT.parent / "shared" / "realbags"))


@pytest.fixture
def realbag() -> Callable[[str], Path]:
    """``realbag("sqlite3_talker")`` → its path; the test fails with the reason when absent."""

    def get(name: str) -> Path:
        path = REAL / name
        if not (path / "metadata.yaml").is_file():
            pytest.fail(f"the real rosbag2 bag {path} is missing: the project expects ../shared/realbags beside "
                        f"it (or set PLIANT_REALBAGS)")
        return path

    return get


@pytest.fixture
def realbags() -> Path:
    """The folder of the real rosbag2 bags (the test fails with the reason when absent)."""
    if not REAL.is_dir():
        pytest.fail(f"the real rosbag2 bags are missing at {REAL} (set PLIANT_REALBAGS)")
    return REAL
