"""The serial actuator backend against an emulated device on a pseudo-terminal: it drives and
reads back, and a device that faults, answers garbage or stops answering raises a clear
DriverError (never a hang, never a crash)."""

from __future__ import annotations

import math
from collections.abc import Iterator

import pytest
from emulator import ActuatorEmulator

from pliant_core.errors import ConfigError
from pliant_drivers.registry import load
from pliant_drivers.serial_actuator import DriverError


@pytest.fixture
def device() -> Iterator[ActuatorEmulator]:
    emu = ActuatorEmulator()
    yield emu
    emu.close()


def test_drives_and_reads_back_in_si_units(device: ActuatorEmulator) -> None:
    act = load("needle_actuator", "serial", {"serial_port": device.path, "reply_timeout_s": 0.2})
    act.enable()
    assert device.commands[:2] == ["DIS", "EN"], "enabled only after a clean disable"
    r = act.drive(0.005, math.pi, 0.01)
    assert r.insertion_speed == pytest.approx(0.005) and r.rotation_speed == pytest.approx(math.pi)
    act.stop()
    assert device.commands[-2:] == ["V 0 0", "DIS"] and not device.enabled
    act.close()


@pytest.mark.parametrize(("mode", "message"), [("fault", "FAULT:E42"), ("garbage", "unexpected reply"),
                                                ("silent", "no reply")])
def test_a_misbehaving_device_raises_a_clear_error(device: ActuatorEmulator, mode: str, message: str) -> None:
    act = load("needle_actuator", "serial", {"serial_port": device.path, "reply_timeout_s": 0.1})
    act.enable()
    act.drive(0.001, 0.0, 0.01)
    device.mode = mode
    with pytest.raises(DriverError, match=message):
        act.drive(0.001, 0.0, 0.01)
    act.close()  # best effort on a dead device: no exception


def test_missing_port_is_a_configuration_error() -> None:
    with pytest.raises(ConfigError, match="serial_port"):
        load("needle_actuator", "serial", {})
    with pytest.raises(ConfigError, match="cannot open"):
        load("needle_actuator", "serial", {"serial_port": "/dev/does-not-exist"})
