"""An emulated NDI Aurora on a pseudo-terminal pair: enough of NDI's serial command set (with
its CRC16) for ndicapi's probe and for scikit-surgerynditracker to connect, find one wired
tool, start tracking and read TX frames. The tool's pose and visibility are set by the test;
``mode = "garbage"`` answers every command with a reply whose CRC is wrong, ``"silent"``
stops answering."""

from __future__ import annotations

import json
import subprocess
import sys
from typing import Any

import numpy as np
from emulator import PtyDevice

_ODD = (0, 1, 1, 0, 1, 0, 0, 1, 1, 0, 0, 1, 0, 1, 1, 0)


def crc16(text: str) -> int:
    """NDI's running CRC16 (polynomial x^16 + x^15 + x^2 + 1) of an ASCII string."""
    crc = 0
    for ch in text.encode("ascii"):
        data = (ch ^ (crc & 0xFF)) & 0xFF
        crc >>= 8
        if _ODD[data & 0x0F] ^ _ODD[data >> 4]:
            crc ^= 0xC001
        data <<= 6
        crc ^= data
        data <<= 1
        crc ^= data
    return crc & 0xFFFF


def _signed(value: float, digits: int) -> str:
    return f"{'+' if value >= 0 else '-'}{round(abs(value)):0{digits}d}"


class AuroraEmulator(PtyDevice):
    HANDLE = 0x0A
    terminator = b"\r"

    def __init__(self) -> None:
        super().__init__()
        self.visible = True
        self.position_mm = np.array([12.34, -5.67, 89.01])
        self.quaternion = np.array([1.0, 0.0, 0.0, 0.0])  # (w, x, y, z)
        self.rms_mm = 0.05
        self.frame = 100
        self.initialised = self.enabled = self.tracking = False
        self.thread.start()

    def send(self, body: str) -> None:
        crc = crc16(body) ^ (0x1234 if self.mode == "garbage" else 0)
        self.write(f"{body}{crc:04X}\r".encode("ascii"))

    def tx_reply(self) -> str:
        self.frame += 1
        head = f"01{self.HANDLE:02X}"
        if not self.visible:
            return f"{head}MISSING{0x00000000:08X}{self.frame:08X}\n0000"
        q = "".join(_signed(v * 1e4, 5) for v in self.quaternion)
        t = "".join(_signed(v * 1e2, 6) for v in self.position_mm)
        return f"{head}{q}{t}{_signed(self.rms_mm * 1e4, 5)}{0x00000031:08X}{self.frame:08X}\n0000"

    def handle(self, raw: str) -> None:
        self.commands.append(raw)
        if self.mode == "silent":
            return
        if raw.startswith("GETINFO:"):  # the probe, without ndiCommand's CRC
            self.send("Features.Firmware.Version=008.000")
            return
        name, _, rest = raw.partition(":")
        args, crc = rest[:-4], rest[-4:]
        if name != "INIT" and f"{crc16(name + ':' + args):04X}" != crc:
            self.send("ERROR04")  # invalid CRC in the command
            return
        if name in ("INIT", "COMM", "PINIT", "PENA", "TSTART", "TSTOP"):
            self.initialised |= name == "PINIT"
            self.enabled |= name == "PENA"
            self.tracking = name == "TSTART" or (self.tracking and name != "TSTOP")
            self.send("OKAY")
        elif name == "PHSR":
            if args == "02":  # not yet initialised
                self.send("00" if self.initialised else f"01{self.HANDLE:02X}001")
            elif args == "03":  # initialised, not enabled
                self.send(f"01{self.HANDLE:02X}031" if self.initialised and not self.enabled else "00")
            else:
                self.send(f"01{self.HANDLE:02X}031")
        elif name == "VER":
            self.send("Aurora Control Firmware\nNDI S/N: P6-00042\nFreeze Tag: AURORA Rev 008\n"
                      "Freeze Date: 01/01/2020")
        elif name == "TX":
            self.send(self.tx_reply() if self.tracking else "ERROR0C")
        else:
            self.send("ERROR01")  # invalid command


class AuroraProcess:
    """The emulator in a child process, for a tracker driven from this process: ndicapi holds
    the GIL through a whole command, so an emulator thread here could never answer it."""

    def __init__(self) -> None:
        self.proc = subprocess.Popen([sys.executable, "-u", __file__], stdin=subprocess.PIPE,
                                     stdout=subprocess.PIPE, text=True)
        assert self.proc.stdout is not None
        self.path = self.proc.stdout.readline().strip()

    def ask(self, line: str) -> str:
        assert self.proc.stdin is not None and self.proc.stdout is not None
        self.proc.stdin.write(line + "\n")
        self.proc.stdin.flush()
        return self.proc.stdout.readline().strip()

    def set(self, **values: Any) -> None:
        self.ask(json.dumps(values))

    def commands(self) -> list[str]:
        return list(json.loads(self.ask('"commands"')))

    def close(self) -> None:
        self.proc.kill()
        self.proc.wait(timeout=10)


def _serve_control() -> None:
    emu = AuroraEmulator()
    print(emu.path, flush=True)
    for line in sys.stdin:
        msg = json.loads(line)
        if msg == "commands":
            print(json.dumps(emu.commands), flush=True)
            continue
        for key, value in msg.items():
            setattr(emu, key, np.asarray(value, float) if isinstance(value, list) else value)
        print("ok", flush=True)


if __name__ == "__main__":
    _serve_control()
