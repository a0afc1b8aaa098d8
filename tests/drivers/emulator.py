"""An emulated serial stepper/servo controller on a pseudo-terminal pair, speaking the
protocol of pliant_drivers.serial_actuator; it can misbehave on cue."""

from __future__ import annotations

import os
import threading
import time


class ActuatorEmulator:
    """``mode``: "normal", "silent" (stops answering), "garbage" (answers noise), "fault"."""

    def __init__(self) -> None:
        self.master, self.slave = os.openpty()
        self.path = os.ttyname(self.slave)
        self.mode = "normal"
        self.enabled = False
        self.pos_mm = self.rot_deg = self.v = self.w = 0.0
        self.last = time.monotonic()
        self.commands: list[str] = []
        self.stopped = threading.Event()
        self.thread = threading.Thread(target=self.serve, daemon=True)
        self.thread.start()

    def reply(self, text: str) -> None:
        try:
            os.write(self.master, (text + "\n").encode("ascii"))
        except OSError:  # closed at teardown while the node still says goodbye
            self.stopped.set()

    def integrate(self) -> None:
        now = time.monotonic()
        dt, self.last = now - self.last, now
        if self.enabled:
            self.pos_mm += self.v * dt
            self.rot_deg += self.w * dt

    def handle(self, line: str) -> None:
        self.commands.append(line)
        if self.mode == "silent":
            return
        if self.mode == "garbage":
            self.reply("#?%& 17")
            return
        self.integrate()
        words = line.split()
        if not words:
            self.reply("ERR 1 empty")
        elif words[0] == "EN":
            self.enabled, self.v, self.w = True, 0.0, 0.0
            self.reply("OK")
        elif words[0] in ("DIS", "ESTOP"):
            self.enabled, self.v, self.w = False, 0.0, 0.0
            self.reply("OK")
        elif words[0] == "V" and len(words) == 3:
            if not self.enabled:
                self.reply("ERR 3 disabled")
                return
            self.v, self.w = float(words[1]), float(words[2])
            self.reply("OK")
        elif words[0] == "Q":
            status = "FAULT:E42" if self.mode == "fault" else "OK"
            self.reply(f"P {self.pos_mm:.6f} {self.rot_deg:.6f} {self.v:.6f} {self.w:.6f} {status}")
        else:
            self.reply("ERR 2 unknown command")

    def serve(self) -> None:
        buf = b""
        while not self.stopped.is_set():
            try:
                chunk = os.read(self.master, 1024)
            except OSError:
                return
            buf += chunk
            while b"\n" in buf:
                line, buf = buf.split(b"\n", 1)
                self.handle(line.decode("ascii", errors="replace").strip())

    def close(self) -> None:
        self.stopped.set()
        for fd in (self.slave, self.master):
            try:
                os.close(fd)
            except OSError:
                pass
