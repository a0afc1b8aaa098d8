"""The ``ndi`` tracker backend against an emulated NDI Aurora on a serial port (a pseudo-
terminal speaking NDI's command set with its CRCs, through the real ndicapi and
scikit-surgerynditracker): it probes, connects, finds the wired tool and tracks; poses come
back in SI units; a missing tool, a reply with a bad CRC and a silent device are told apart,
and the magnetic_tracker node on it publishes poses and keeps running through a fault."""

from __future__ import annotations

import math
from collections.abc import Iterator

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import PoseStamped
from ndi_emulator import AuroraEmulator, AuroraProcess, crc16

from pliant_core.errors import ConfigError
from pliant_drivers.interfaces import DriverError
from pliant_drivers.tracker import NdiTracker
from pliant_nodes import conversions as cv
from pliant_orchestrator.scenario import NodeSpec
from pliant_orchestrator.testing import Graph, contract_qos, wait_until

HALF = math.radians(15.0)  # a 30° rotation about z
QUATERNION = [math.cos(HALF), 0.0, 0.0, math.sin(HALF)]


@pytest.fixture
def aurora() -> Iterator[AuroraProcess]:
    emu = AuroraProcess()
    emu.set(quaternion=QUATERNION)
    yield emu
    emu.close()


def test_emulator_crc_matches_the_replies_ndi_documents() -> None:
    assert (crc16("OKAY"), crc16("INIT:"), crc16("RESET")) == (0xA896, 0xE3A5, 0xBE6F)


def test_connects_tracks_and_reports_in_si_units(aurora: AuroraProcess) -> None:
    tracker = NdiTracker({"tracker_type": "aurora", "serial_port": aurora.path})
    s = tracker.sample(None)
    assert s.visible
    np.testing.assert_allclose(s.position, [0.01234, -0.00567, 0.08901], atol=1e-8)  # m, from mm
    c, n = math.cos(2 * HALF), math.sin(2 * HALF)
    np.testing.assert_allclose(s.rotation, [[c, -n, 0], [n, c, 0], [0, 0, 1]], atol=2e-4)
    assert s.quality == pytest.approx(5e-5) and s.frame == 101, "RMS error in m; the tracker's frame number"
    aurora.set(visible=False)
    s = tracker.sample(None)
    assert not s.visible and s.reason == "missing" and s.frame == 102
    aurora.set(visible=True, position_mm=[-1.5, 2.25, 40.0])
    np.testing.assert_allclose(tracker.sample(None).position, [-0.0015, 0.00225, 0.04], atol=1e-8)
    tracker.close()
    sent = [c.split(":")[0] for c in aurora.commands()]
    for a, b in [("INIT", "COMM"), ("COMM", "PINIT"), ("PINIT", "PENA"), ("PENA", "TSTART"), ("TSTART", "TX")]:
        assert sent.index(a) < sent.index(b), f"{a} before {b}: {sent}"
    assert sent[-1] == "TSTOP", "tracking stopped on close"


def test_a_bad_reply_or_a_silent_device_is_a_driver_error_not_an_old_frame(aurora: AuroraProcess) -> None:
    tracker = NdiTracker({"tracker_type": "aurora", "serial_port": aurora.path})
    assert tracker.sample(None).visible
    aurora.set(mode="garbage")
    with pytest.raises(DriverError, match="CRC"):
        tracker.sample(None)
    aurora.set(mode="normal")
    assert tracker.sample(None).visible, "recovers when the replies are sound again"
    aurora.set(mode="silent")
    with pytest.raises(DriverError, match=r"(?i)timeout"):
        tracker.sample(None)  # ndicapi waits 5 s for a reply
    aurora.set(mode="normal")
    tracker.close()


def test_no_device_on_the_port_is_a_configuration_error() -> None:
    with pytest.raises(ConfigError, match="cannot open the NDI tracker"):
        NdiTracker({"tracker_type": "aurora", "serial_port": "/dev/nonexistent-ndi"})


@pytest.mark.graph
def test_magnetic_tracker_node_on_the_emulated_aurora(graph: Graph) -> None:
    emu = AuroraEmulator()  # a thread here: the node's ndicapi runs in its own process
    try:
        poses = graph.collect(PoseStamped, "/tracker/pose", contract_qos("tracker_pose"))
        status = graph.collect(DiagnosticStatus, "/tracker/status", contract_qos("tracker_status"))
        proc = graph.start(NodeSpec(name="magnetic_tracker", package="pliant_nodes", executable="magnetic_tracker",
                                    parameters={"backend": "ndi", "tracker_type": "aurora", "serial_port": emu.path,
                                                "rate_hz": 20.0}))
        graph.wait_for(poses, 3, timeout_s=30)
        p = poses[-1].pose.position
        assert (p.x, p.y, p.z) == pytest.approx((0.01234, -0.00567, 0.08901), abs=1e-8)
        frames = [int({kv.key: kv.value for kv in s.values}["frame_number"]) for s in status[:3]]
        assert frames == sorted(frames) and frames[0] > 100, "NDI's frame numbers"
        emu.mode = "garbage"
        n = len(poses)
        assert not wait_until(lambda: len(poses) > n + 1, 1.0), "no pose published from a bad reply"
        bad = [s for s in list(status) if {kv.key: kv.value for kv in s.values}["reason"] == "driver_error"]
        assert bad and bad[-1].level == DiagnosticStatus.ERROR and "CRC" in bad[-1].message, "the status says why"
        assert all({kv.key: kv.value for kv in s.values}["visible"] == "0" for s in bad)
        emu.mode = "normal"
        assert wait_until(lambda: len(poses) > n + 3, 10.0), "back once the device answers"
        assert proc.poll() is None, "the node kept running"
        assert cv.seconds_from_stamp(poses[-1].header.stamp) > 0
    finally:
        emu.close()
