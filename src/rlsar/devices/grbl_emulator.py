"""A grbl 1.1 emulator on a pseudo-terminal, for tests and for trying the hardware path.

It answers like grbl does: the greeting after a soft reset (Ctrl-X), ``$$``,
``ok`` when a line is accepted, ``error:N`` for a bad line, status reports
(``<Run|MPos:…|FS:…>``) for ``?`` while the carriage moves at the commanded
feed, feed hold (``!``), resume (``~``), ``$X`` to unlock an alarm, and an
``ALARM:N`` that a test can trigger mid-move. Use :attr:`port_url` as the
driver's URL.

    python -m rlsar.devices.grbl_emulator     # prints its serial:// URL and runs
"""

from __future__ import annotations

import math
import os
import re
import select
import threading
import time
import tty

GREETING = "Grbl 1.1h ['$' for help]"
SETTINGS = ["$0=10", "$1=25", "$100=80.000", "$101=80.000", "$110=24000.000", "$111=24000.000",
            "$130=3000.000", "$131=2000.000"]
_MOVE = re.compile(r"^(G53)?G0?1(?![0-9])")  # G53: machine coordinates (no offsets here)


class GrblEmulator:
    """An emulated grbl controller behind a pty; start with :meth:`start`, stop with :meth:`stop`.

    Args:
        time_scale: simulated seconds per real second (moves run this much faster).
        alarm_after_s: raise ``ALARM:1`` (hard limit) this long (real time) into the next move.
        wco_mm: a work coordinate offset; reports then alternate WPos with WCO fields.
    """

    def __init__(self, *, time_scale: float = 1.0, alarm_after_s: float | None = None,
                 wco_mm: tuple[float, float, float] | None = None) -> None:
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)
        self.port_url = f"serial://{os.ttyname(self.slave)}?baud=115200"
        self.time_scale = time_scale
        self.alarm_after_s = alarm_after_s
        self.wco_mm = wco_mm
        self.pos = [0.0, 0.0, 0.0]  # [mm] machine position
        self.moves: list[tuple[float, float, float]] = []  # received (x, y, feed) in mm, mm/min
        self.lines: list[str] = []
        self._queue: list[tuple[float, float, float]] = []
        self._segment: tuple[list[float], list[float], float, float] | None = None
        self._state = "Idle"
        self._hold = False
        self._alarm = False
        self._reports = 0
        self._running = False
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._lock = threading.Lock()

    def start(self) -> GrblEmulator:
        """Run the emulator in a background thread."""
        self._running = True
        self._thread.start()
        return self

    def stop(self) -> None:
        """Stop and close the pty."""
        self._running = False
        self._thread.join(timeout=2)
        for fd in (self.master, self.slave):
            try:
                os.close(fd)
            except OSError:
                pass

    def _send(self, text: str) -> None:
        try:
            os.write(self.master, (text + "\r\n").encode("ascii"))
        except OSError:
            pass

    def _run(self) -> None:
        buf = b""
        last = time.monotonic()
        move_started = None
        while self._running:
            ready, _, _ = select.select([self.master], [], [], 0.005)
            now = time.monotonic()
            with self._lock:
                self._advance((now - last) * self.time_scale)
            last = now
            if self._segment is not None and move_started is None:
                move_started = now
            if self._segment is None and not self._queue:
                move_started = None
            if (self.alarm_after_s is not None and move_started is not None
                    and now - move_started >= self.alarm_after_s and not self._alarm):
                self._alarm = True
                self._queue.clear()
                self._segment = None
                self._state = "Alarm"
                self._send("ALARM:1")
            if not ready:
                continue
            try:
                data = os.read(self.master, 1024)
            except OSError:
                return
            for byte in data:
                ch = bytes([byte])
                if ch == b"\x18":
                    self._reset()
                elif ch == b"?":
                    self._send(self._report())
                elif ch == b"!":
                    self._hold = True
                    if self._segment is not None or self._queue:
                        self._state = "Hold:0"
                elif ch == b"~":
                    self._hold = False
                    if self._state.startswith("Hold"):
                        self._state = "Run"
                elif ch in (b"\n", b"\r"):
                    line, buf = buf.decode("ascii", "replace").strip(), b""
                    if line:
                        self._line(line)
                else:
                    buf += ch

    def _reset(self) -> None:
        with self._lock:
            self._queue.clear()
            self._segment = None
            self._hold = False
            self._state = "Alarm" if self._alarm else "Idle"
        self._send("")
        self._send(GREETING)
        if self._alarm:
            self._send("[MSG:'$H'|'$X' to unlock]")

    def _line(self, line: str) -> None:
        self.lines.append(line)
        upper = line.upper().replace(" ", "")
        if upper == "$$":
            for s in SETTINGS:
                self._send(s)
            self._send("ok")
        elif upper == "$#":  # no work offsets on this board: machine and work coordinates agree
            for name in ("G54", "G55", "G56", "G57", "G58", "G59", "G28", "G30", "G92"):
                self._send(f"[{name}:0.000,0.000,0.000]")
            self._send("ok")
        elif upper == "$X":
            self._alarm = False
            self._state = "Idle"
            self._send("[MSG:Caution: Unlocked]")
            self._send("ok")
        elif self._alarm:
            self._send("error:9")
        elif upper.startswith("G21") or upper.startswith("G90"):
            self._send("ok")
        elif _MOVE.match(upper):
            words = dict(re.findall(r"([XYZF])(-?\d+(?:\.\d*)?)", _MOVE.sub("", upper)))
            if "F" not in words:
                self._send("error:22")
                return
            x = float(words.get("X", self.pos[0]))
            y = float(words.get("Y", self.pos[1]))
            feed = float(words["F"])
            with self._lock:
                self._queue.append((x, y, feed))
                self.moves.append((x, y, feed))
            self._send("ok")
        else:
            self._send("error:20")

    def _advance(self, dt: float) -> None:
        if self._hold or self._alarm:
            return
        while dt > 0:
            if self._segment is None:
                if not self._queue:
                    self._state = "Idle"
                    return
                x, y, feed = self._queue.pop(0)
                start = list(self.pos[:2])
                length = math.hypot(x - start[0], y - start[1])
                self._segment = (start, [x, y], feed / 60.0, length)
                self._done = 0.0
                self._state = "Run"
            start, end, speed, length = self._segment
            step = min(dt * speed, length - self._done)
            self._done += step
            dt -= step / speed if speed > 0 else dt
            f = self._done / length if length > 0 else 1.0
            self.pos[0] = start[0] + f * (end[0] - start[0])
            self.pos[1] = start[1] + f * (end[1] - start[1])
            if self._done >= length - 1e-9:
                self.pos[0], self.pos[1] = end
                self._segment = None

    def _report(self) -> str:
        with self._lock:
            x, y, z = self.pos
            state = self._state
            feed = self._segment[2] * 60 if self._segment else 0.0
        self._reports += 1
        if self.wco_mm is not None:
            wx, wy, wz = (x - self.wco_mm[0], y - self.wco_mm[1], z - self.wco_mm[2])
            wco = f"|WCO:{self.wco_mm[0]:.3f},{self.wco_mm[1]:.3f},{self.wco_mm[2]:.3f}" \
                if self._reports % 10 == 1 else ""
            return f"<{state}|WPos:{wx:.3f},{wy:.3f},{wz:.3f}|FS:{feed:.0f},0{wco}>"
        return f"<{state}|MPos:{x:.3f},{y:.3f},{z:.3f}|FS:{feed:.0f},0|Pn:>"


def main() -> None:  # pragma: no cover - manual use
    """Run an emulator until interrupted."""
    emu = GrblEmulator().start()
    print(emu.port_url, flush=True)
    try:
        while True:
            time.sleep(1)
    except KeyboardInterrupt:
        emu.stop()


if __name__ == "__main__":  # pragma: no cover
    main()
