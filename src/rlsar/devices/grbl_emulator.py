"""A grbl 1.1 emulator on a pseudo-terminal, for tests and for trying the hardware path.

It answers as the grbl 1.1h firmware does (checked against the firmware's own
sources compiled for this computer, docs/hardware.md): the greeting after a
soft reset (Ctrl-X), ``$$`` and ``$N=V``, ``$I``, ``$#``, ``ok`` when a line is
accepted, ``error:N`` for a bad one, status reports for ``?`` while the
carriage moves at the commanded feed, feed hold (``!``), resume (``~``), the
feed override bytes (0x90-0x94, reported now and then as ``Ov:``).
Like the firmware, a ``G1`` target is a work coordinate (machine = target +
G54 + G92) and ``G53 G1`` a machine one; ``$10`` picks MPos or WPos reports,
``$13=1`` reports inches, ``$22=1`` starts locked in Alarm until ``$H`` (which
homes to machine 0, so the travel is −``$130``…0) or ``$X``, ``$20=1`` raises
``ALARM:2`` for a target beyond the travel, ``$C`` is check mode, ``$SLP``
sleeps until a reset (which wakes in Alarm). Tests can open the safety door,
silence the board, jam it (Run with no steps), or trigger ``ALARM:1`` mid-move. Use :attr:`port_url` as
the driver's URL.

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
BUILD_INFO = ("[VER:1.1h.20190830:]", "[OPT:V,15,128]")
SETTINGS = {"$0": "10", "$1": "25", "$10": "1", "$13": "0", "$20": "0", "$21": "0", "$22": "0",
            "$23": "0", "$24": "25.000", "$25": "500.000", "$27": "1.000", "$100": "80.000",
            "$101": "80.000", "$110": "24000.000", "$111": "24000.000", "$120": "1000.000",
            "$121": "1000.000", "$130": "3000.000", "$131": "2000.000"}
MM_PER_INCH = 25.4
_MOVE = re.compile(r"^(G53)?G0?1(?![0-9])")
_WORDS = re.compile(r"([XYZF])(-?\d+(?:\.\d*)?)")


class GrblEmulator:
    """An emulated grbl controller behind a pty; start with :meth:`start`, stop with :meth:`stop`.

    Args:
        time_scale: simulated seconds per real second (moves and homing run this much faster).
        alarm_after_s: raise ``ALARM:1`` (hard limit) this long (real time) into the next move.
        wco_mm: a G54 work offset in force from power-up.
        settings: ``$N`` values that differ from :data:`SETTINGS` (as if stored in its EEPROM).
        limit_switches: whether ``$H`` finds its switches (the firmware simulator has none,
            so its homing cycle never ends).
    """

    def __init__(self, *, time_scale: float = 1.0, alarm_after_s: float | None = None,
                 wco_mm: tuple[float, float, float] | None = None,
                 settings: dict[str, str] | None = None, limit_switches: bool = True) -> None:
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)
        self.port_url = f"serial://{os.ttyname(self.slave)}?baud=115200"
        self.time_scale = time_scale
        self.alarm_after_s = alarm_after_s
        self.settings = {**SETTINGS, **(settings or {})}
        self.limit_switches = limit_switches
        self.g54 = list(wco_mm or (0.0, 0.0, 0.0))
        self.g92 = [0.0, 0.0, 0.0]
        self.pos = [0.0, 0.0, 0.0]  # [mm] machine position
        self.moves: list[tuple[float, float, float]] = []  # machine (x, y) [mm] and feed [mm/min]
        self.lines: list[str] = []
        self.silent = False  # a board that stopped answering: bytes go in, nothing comes out
        self.jammed = False  # steps stop coming while grbl still says Run (a stalled planner)
        self.feed_override = 100  # [%] set by the realtime bytes 0x90-0x94, reported as Ov:
        self._override_changed = False
        self._queue: list[tuple[float, float, float]] = []
        self._segment: tuple[list[float], list[float], float, float] | None = None
        self._alarm = self.settings["$22"] == "1"  # power-up with homing on: locked until $H or $X
        self._state = "Alarm" if self._alarm else "Idle"
        self._hold = False
        self._door = False
        self._check_mode = False
        self._homing_until: float | None = None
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

    def open_door(self, is_open: bool = True) -> None:
        """Open (or close) the safety door: motion holds in ``Door`` until closed and resumed."""
        with self._lock:
            self._door = is_open
            if is_open:
                self._state = "Door:0"
            elif self._state.startswith("Door"):
                self._state = "Hold:0"

    @property
    def wco(self) -> list[float]:
        """The work offset in force, G54 + G92 [mm]."""
        return [a + b for a, b in zip(self.g54, self.g92, strict=True)]

    def _send(self, text: str) -> None:
        if self.silent:
            return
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
            if self._homing_until is not None and now >= self._homing_until:
                self._homing_until = None
                self.pos[:2] = [0.0, 0.0]  # at the switches: machine 0, travel negative
                self._alarm, self._state = False, "Idle"
                self._send("ok")
            if self._segment is not None and move_started is None:
                move_started = now
            if self._segment is None and not self._queue:
                move_started = None
            if (self.alarm_after_s is not None and move_started is not None
                    and now - move_started >= self.alarm_after_s and not self._alarm):
                self._raise_alarm(1)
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
                    if not self._door:
                        self._hold = False
                        if self._state.startswith("Hold"):
                            self._state = "Run"
                elif 0x90 <= byte <= 0x94:
                    self._override(byte)
                elif ch in (b"\n", b"\r"):
                    line, buf = buf.decode("ascii", "replace").strip(), b""
                    if line:
                        self._line(line)
                else:
                    buf += ch

    def _override(self, byte: int) -> None:
        """The feed override bytes: 0x90 100 %, 0x91/0x92 ±10 %, 0x93/0x94 ±1 %, kept in 10-200 %."""
        step = {0x91: 10, 0x92: -10, 0x93: 1, 0x94: -1}.get(byte)
        with self._lock:
            value = 100 if step is None else self.feed_override + step
            self.feed_override = max(10, min(200, value))
            self._override_changed = True

    def _raise_alarm(self, code: int) -> None:
        self._alarm = True
        self._queue.clear()
        self._segment = None
        self._state = "Alarm"
        self._send(f"ALARM:{code}")

    def _reset(self) -> None:
        with self._lock:
            if self._state == "Sleep":
                self._alarm = True  # grbl wakes from sleep locked: position may be lost
            self._queue.clear()
            self._segment = None
            self._hold = False
            self._check_mode = False
            self._homing_until = None
            self.g92 = [0.0, 0.0, 0.0]
            self._state = "Alarm" if self._alarm else ("Door:0" if self._door else "Idle")
        self._send("")
        self._send(GREETING)
        if self._alarm:
            self._send("[MSG:'$H'|'$X' to unlock]")

    def _line(self, line: str) -> None:
        self.lines.append(line)
        upper = line.upper().replace(" ", "")
        if self._state == "Sleep" or self._homing_until is not None:
            return  # asleep, or homing: grbl does not answer until it is done
        if upper == "$$":
            for key, value in sorted(self.settings.items(), key=lambda kv: int(kv[0][1:])):
                self._send(f"{key}={value}")
            self._send("ok")
        elif upper == "$I":
            for text in BUILD_INFO:
                self._send(text)
            self._send("ok")
        elif upper == "$#":
            for name in ("G54", "G55", "G56", "G57", "G58", "G59", "G28", "G30", "G92"):
                v = self.g54 if name == "G54" else self.g92 if name == "G92" else (0.0, 0.0, 0.0)
                self._send(f"[{name}:{v[0]:.3f},{v[1]:.3f},{v[2]:.3f}]")
            self._send("ok")
        elif re.match(r"^\$\d+=", upper):
            self._setting(upper)
        elif upper == "$X":
            self._alarm = False
            self._state = "Idle"
            self._send("[MSG:Caution: Unlocked]")
            self._send("ok")
        elif upper == "$H":
            if self.settings["$22"] != "1":
                self._send("error:5")  # homing is not enabled
            elif self.limit_switches:
                travel = max(float(self.settings["$130"]), float(self.settings["$131"]))
                seek_s = 60.0 * travel / float(self.settings["$25"])
                self._state = "Home"
                self._homing_until = time.monotonic() + seek_s / self.time_scale
            else:
                self._state = "Home"
                self._homing_until = math.inf  # searches for a switch that never closes
        elif upper == "$C":
            self._check_mode = not self._check_mode
            self._send("[MSG:Enabled]" if self._check_mode else "[MSG:Disabled]")
            self._send("ok")
            self._state = "Check" if self._check_mode else self._state
            if not self._check_mode:
                self._reset()
        elif upper == "$SLP":
            self._send("ok")
            self._send("[MSG:Sleeping]")
            self._state = "Sleep"
        elif self._alarm:
            self._send("error:9")
        elif upper.startswith("G21") or upper.startswith("G90"):
            self._send("ok")
        elif upper.startswith("G10L2P1"):
            words = dict(_WORDS.findall(upper[len("G10L2P1"):]))
            for i, axis in enumerate("XYZ"):
                if axis in words:
                    self.g54[i] = float(words[axis])
            self._send("ok")
        elif upper.startswith("G92"):
            words = dict(_WORDS.findall(upper[3:]))
            for i, axis in enumerate("XYZ"):  # the current position becomes the given work coordinate
                if axis in words:
                    self.g92[i] = self.pos[i] - self.g54[i] - float(words[axis])
            self._send("ok")
        elif _MOVE.match(upper):
            self._move(upper)
        else:
            self._send("error:20")

    def _setting(self, upper: str) -> None:
        key, value = upper.split("=", 1)
        if key not in self.settings:
            self._send("error:3")
            return
        if key == "$20" and value.startswith("1") and self.settings["$22"] != "1":
            self._send("error:10")  # soft limits need homing
            return
        self.settings[key] = value
        self._send("ok")

    def _move(self, upper: str) -> None:
        machine = upper.startswith("G53")
        words = dict(_WORDS.findall(_MOVE.sub("", upper)))
        if "F" not in words:
            self._send("error:22")
            return
        offset = (0.0, 0.0) if machine else self.wco[:2]
        x = float(words["X"]) + offset[0] if "X" in words else self.pos[0]
        y = float(words["Y"]) + offset[1] if "Y" in words else self.pos[1]
        feed = float(words["F"])
        self.moves.append((x, y, feed))
        if self.settings["$20"] == "1" and not self._within_travel(x, y):
            self._send("ok")
            self._raise_alarm(2)  # soft limit: the target exceeds the machine travel
            return
        self._send("ok")
        if self._check_mode:
            return
        with self._lock:
            self._queue.append((x, y, feed))

    def _within_travel(self, x: float, y: float) -> bool:
        tx, ty = float(self.settings["$130"]), float(self.settings["$131"])
        return -tx - 1e-6 <= x <= 1e-6 and -ty - 1e-6 <= y <= 1e-6

    def _advance(self, dt: float) -> None:
        if self._hold or self._door or self._alarm or self._state == "Sleep" or self.jammed:
            return
        while dt > 0:
            if self._segment is None:
                if not self._queue:
                    if not self._check_mode and self._homing_until is None:
                        self._state = "Idle"
                    return
                x, y, feed = self._queue.pop(0)
                start = list(self.pos[:2])
                length = math.hypot(x - start[0], y - start[1])
                self._segment = (start, [x, y], feed / 60.0, length)
                self._done = 0.0
                self._state = "Run"
            start, end, speed, length = self._segment
            speed *= self.feed_override / 100.0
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
            state = "Check" if self._check_mode else self._state
            feed = self._segment[2] * 60 * self.feed_override / 100 if self._segment else 0.0
            override = self._override_changed or self._reports % 10 == 5
            self._override_changed = False
        self._reports += 1
        wco = self.wco
        scale = MM_PER_INCH if self.settings["$13"] == "1" else 1.0
        wco_field = (f"|WCO:{wco[0] / scale:.3f},{wco[1] / scale:.3f},{wco[2] / scale:.3f}"
                     if self._reports % 10 == 1 else "")
        if self.settings["$10"].startswith("0"):  # work positions: WPos = MPos − WCO
            name, p = "WPos", (x - wco[0], y - wco[1], z - wco[2])
        else:
            name, p = "MPos", (x, y, z)
        ov_field = f"|Ov:{self.feed_override},100,100" if override else ""
        return (f"<{state}|{name}:{p[0] / scale:.3f},{p[1] / scale:.3f},{p[2] / scale:.3f}"
                f"|FS:{feed:.0f},0{wco_field}{ov_field}>")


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
