"""Needle actuator backend ``serial``: a stepper/servo controller on a serial line.

Protocol (ASCII lines ending in ``\\n``; every command gets exactly one reply line):

==========================  =====================================================
host → device               device → host
==========================  =====================================================
``EN``                      ``OK`` (axes enabled, at rest)
``DIS``                     ``OK`` (axes disabled)
``V <mm/s> <deg/s>``        ``OK`` (insertion and rotation speed)
``Q``                       ``P <mm> <deg> <mm/s> <deg/s> <status>`` where status is
                            ``OK`` or ``FAULT:<code>``
``ESTOP``                   ``OK`` (stops at once, disables)
any command                 ``ERR <code> <text>`` when refused
==========================  =====================================================

Parameters read: ``serial_port`` (required), ``baudrate`` (115200), ``reply_timeout_s``
(0.05). A fault, an ``ERR``, a reply that does not parse or no reply within the timeout
raises :class:`DriverError`; the node then stops the axes and latches its e-stop.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, ClassVar

import numpy as np
from numpy.typing import NDArray

from pliant_core.errors import ConfigError
from pliant_core.params import Param
from pliant_drivers.interfaces import ActuatorReading, DriverError

FloatArray = NDArray[np.float64]


__all__ = ["DriverError", "SerialNeedleActuator"]


class SerialNeedleActuator:
    # The backend's own parameters: the node declares them when this backend is chosen.
    PARAMS: ClassVar[dict[str, Param]] = {
        "serial_port": Param("", "serial: the controller's port (e.g. /dev/ttyUSB0)"),
        "baudrate": Param(115200, "serial: baud rate", 300, 4000000),
        "reply_timeout_s": Param(0.05, "serial: longest wait for a reply, s", 1e-3, 10.0),
    }

    def __init__(self, params: Mapping[str, Any]) -> None:
        port = str(params.get("serial_port", ""))
        if not port:
            raise ConfigError("backend serial needs serial_port (e.g. /dev/ttyUSB0)")
        try:
            import serial
        except ImportError as exc:
            raise ConfigError(f"backend serial needs pyserial: {exc}") from None
        try:
            self.port = serial.Serial(port, baudrate=int(params.get("baudrate", 115200)),
                                      timeout=float(params.get("reply_timeout_s", 0.05)))
        except (serial.SerialException, ValueError, OSError) as exc:
            raise ConfigError(f"cannot open serial port {port}: {exc}") from None
        self.name = port
        self.enabled = False

    def _ask(self, line: str) -> str:
        try:
            self.port.write((line + "\n").encode("ascii"))
            reply = self.port.readline()
        except OSError as exc:
            raise DriverError(f"{self.name}: serial I/O failed on {line.split()[0]}: {exc}") from None
        if not reply.endswith(b"\n"):
            raise DriverError(f"{self.name}: no reply to {line.split()[0]} within the timeout")
        text = reply.decode("ascii", errors="replace").strip()
        if text.startswith("ERR"):
            raise DriverError(f"{self.name}: device refused {line.split()[0]}: {text}")
        return text

    def _ok(self, line: str) -> None:
        text = self._ask(line)
        if text != "OK":
            raise DriverError(f"{self.name}: unexpected reply to {line.split()[0]}: {text!r}")

    def enable(self) -> None:
        self._ok("DIS")
        self._ok("EN")
        self.enabled = True

    def drive(self, insertion_speed: float, rotation_speed: float, dt: float) -> ActuatorReading:
        if not self.enabled:
            raise DriverError(f"{self.name}: drive before enable")
        self._ok(f"V {insertion_speed * 1e3:.6f} {np.degrees(rotation_speed):.6f}")
        text = self._ask("Q")
        parts = text.split()
        if len(parts) != 6 or parts[0] != "P":
            raise DriverError(f"{self.name}: unparseable state reply {text!r}")
        if parts[5] != "OK":
            raise DriverError(f"{self.name}: device reports {parts[5]}")
        try:
            mm, deg, mm_s, deg_s = (float(v) for v in parts[1:5])
        except ValueError:
            raise DriverError(f"{self.name}: unparseable state reply {text!r}") from None
        if not np.all(np.isfinite([mm, deg, mm_s, deg_s])):
            raise DriverError(f"{self.name}: non-finite state {text!r}")
        return ActuatorReading(mm * 1e-3, np.radians(deg), mm_s * 1e-3, np.radians(deg_s))

    def stop(self) -> None:
        """Best effort: zero speed and disable; a dead device must not raise here."""
        for line in ("V 0 0", "DIS"):
            try:
                self._ask(line)
            except DriverError:
                pass
        self.enabled = False

    def close(self) -> None:
        self.stop()
        try:
            self.port.close()
        except OSError:
            pass

    def tip_pose(self) -> FloatArray | None:
        return None
