"""Driver backends by name through entry points: the shipped ones satisfy their Protocols, an
unknown name lists the installed ones, and a third party's package is found like ours."""

from __future__ import annotations

import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from pliant_core.errors import ConfigError
from pliant_drivers.interfaces import NeedleActuatorBackend, TrackerBackend
from pliant_drivers.registry import installed, load


def test_shipped_backends_are_installed_and_satisfy_their_protocols(tmp_path: Path) -> None:
    assert {"sim", "ndi"} <= set(installed("tracker"))
    assert "sim" in installed("needle_actuator")
    sim = load("tracker", "sim", {"seed": 3})
    assert isinstance(sim, TrackerBackend) and sim.needs_truth
    assert sim.sample(np.eye(4)).visible and not sim.sample(None).visible
    rom = tmp_path / "tool.rom"
    rom.write_bytes(b"")
    ndi = load("tracker", "ndi", {"tracker_type": "dummy", "romfiles": str(rom)})
    assert isinstance(ndi, TrackerBackend) and not ndi.needs_truth
    s = ndi.sample(None)
    assert not s.visible and np.all(np.isnan(s.position)), "dummy tools are never visible"
    ndi.close()
    act = load("needle_actuator", "sim", {"entry_position": [0.0, 0.0, 0.0], "entry_orientation": [0.0, 0.0, 0.0],
                                          "true_curvature": 10.0})
    assert isinstance(act, NeedleActuatorBackend)
    assert act.drive(0.005, 0.0, 1.0).insertion == 0.0, "not enabled: it does not move"
    act.enable()
    r = act.drive(0.005, 0.0, 1.0)
    pose = act.tip_pose()
    assert r.insertion == pytest.approx(0.005) and pose is not None and pose[2, 3] > 0.0049


def test_unknown_backend_lists_the_installed_ones() -> None:
    with pytest.raises(ConfigError, match=r"unknown tracker backend 'polhemus'; installed: .*ndi, sim"):
        load("tracker", "polhemus", {})
    with pytest.raises(ConfigError, match="kinds"):
        load("gripper", "sim", {})


def test_a_third_party_backend_is_found_through_its_entry_point(tmp_path: Path,
                                                                 monkeypatch: pytest.MonkeyPatch) -> None:
    (tmp_path / "lab_tracker.py").write_text(textwrap.dedent("""
        import numpy as np
        from pliant_core.needle.devices import TrackerSample

        class LabTracker:
            needs_truth = False

            def __init__(self, params):
                self.offset = float(params.get("offset", 0.0))

            def sample(self, truth):
                return TrackerSample(np.full(3, self.offset), np.eye(3), True, 0.0, 1)

            def close(self):
                pass
    """))
    dist = tmp_path / "lab_tracker-0.1.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: lab-tracker\nVersion: 0.1\n")
    (dist / "entry_points.txt").write_text("[pliant.drivers.tracker]\nlab = lab_tracker:LabTracker\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    assert "lab" in installed("tracker")
    dev = load("tracker", "lab", {"offset": 0.25})
    assert isinstance(dev, TrackerBackend) and dev.sample(None).position.tolist() == [0.25] * 3
    sys.modules.pop("lab_tracker", None)
