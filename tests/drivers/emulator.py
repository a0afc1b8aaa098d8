"""Emulated serial devices on a pseudo-terminal pair: the plumbing (:class:`PtyDevice`) and a
stepper/servo controller speaking the protocol of pliant_drivers.serial_actuator, which can
misbehave on cue."""

from __future__ import annotations

import os
import select
import threading
import time
import tty


class PtyDevice:
    """A device on the master side of a pseudo-terminal pair; clients open ``path``. Each
    command (up to ``terminator``) goes to :meth:`handle` on a thread. The slave stays open
    here too, so the master does not read EIO between two clients."""

    terminator = b"\n"

    def __init__(self) -> None:
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)  # raw before any client opens it: no echo, no CR→LF
        self.path = os.ttyname(self.slave)
        self.mode = "normal"
        self.commands: list[str] = []
        self.stopped = threading.Event()
        self.thread = threading.Thread(target=self.serve, daemon=True)

    def handle(self, command: str) -> None:
        raise NotImplementedError

    def write(self, data: bytes) -> None:
        try:
            os.write(self.master, data)
        except OSError:  # closed at teardown while the client still says goodbye
            self.stopped.set()

    def serve(self) -> None:
        buf = b""
        while not self.stopped.is_set():
            try:
                # Wake up to see ``stopped``: a read blocked past close() would read from the
                # next pty that reuses this descriptor number and steal its commands.
                if not select.select([self.master], [], [], 0.05)[0]:
                    continue
                chunk = os.read(self.master, 1024)
            except (OSError, ValueError):
                return
            buf += chunk
            while self.terminator in buf:
                line, buf = buf.split(self.terminator, 1)
                self.handle(line.decode("ascii", errors="replace"))

    def close(self) -> None:
        self.stopped.set()
        if self.thread.is_alive():
            self.thread.join(timeout=2.0)
        for fd in (self.slave, self.master):
            try:
                os.close(fd)
            except OSError:
                pass


class ActuatorEmulator(PtyDevice):
    """``mode``: "normal", "silent" (stops answering), "garbage" (answers noise), "fault"."""

    def __init__(self) -> None:
        super().__init__()
        self.enabled = False
        self.pos_mm = self.rot_deg = self.v = self.w = 0.0
        self.last = time.monotonic()
        self.thread.start()

    def reply(self, text: str) -> None:
        self.write((text + "\n").encode("ascii"))

    def integrate(self) -> None:
        now = time.monotonic()
        dt, self.last = now - self.last, now
        if self.enabled:
            self.pos_mm += self.v * dt
            self.rot_deg += self.w * dt

    def handle(self, command: str) -> None:
        line = command.strip()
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
