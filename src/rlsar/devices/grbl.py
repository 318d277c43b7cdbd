"""The grbl 1.1 track driver (thesis §3.2.1, §4.1): G-code over serial, position by polling.

``ok`` answers when a line enters grbl's planner buffer, not when the motion
ends, so a move is done only when a status report says ``Idle`` at the
setpoint. Every setpoint is checked against the track bounds before it is
sent; ``error:N`` and ``ALARM:N`` become :class:`GrblError` with grbl's
meaning; on any fault the driver sends a feed hold (``!``).
"""

from __future__ import annotations

import math
import re
import time
from collections.abc import Callable
from dataclasses import dataclass
from urllib.parse import parse_qs, urlparse

from rlsar.config import TrackConfig
from rlsar.errors import TrackError

POLL_HZ = 10.0  # [Hz] status polling while moving (grbl wiki: 5 Hz recommended, 10 Hz works)
ARRIVAL_TOLERANCE_M = 0.0005  # [m] Idle within this of the setpoint counts as arrived
GREETING_TIMEOUT_S = 5.0
LINE_TIMEOUT_S = 5.0
STATUS_RETRY_S = 0.5  # [s] a status report not answered within this is asked for again

GRBL_ERRORS = {
    1: "G-code words consist of a letter and a value; letter was not found",
    2: "numeric value format is not valid or missing an expected value",
    3: "grbl '$' system command was not recognized or supported",
    9: "G-code locked out during alarm or jog state",
    15: "jog target exceeds machine travel",
    20: "unsupported or invalid g-code command found in block",
    22: "feed rate has not yet been set or is undefined",
    33: "motion command has an invalid target",
}
GRBL_ALARMS = {
    1: "hard limit triggered; machine position is likely lost, re-homing is recommended",
    2: "soft limit: the motion target exceeds machine travel",
    3: "reset while in motion; position is likely lost, re-homing is recommended",
    4: "probe fail: the probe is not in the expected initial state",
    5: "probe fail: the probe did not contact the workpiece",
    6: "homing fail: reset during the active homing cycle",
    7: "homing fail: safety door was opened during the active homing cycle",
    8: "homing fail: cycle failed to clear the limit switch when pulling off",
    9: "homing fail: could not find the limit switch within search distance",
}


class GrblError(TrackError):
    """grbl reported an error or an alarm, or stopped answering."""


class GarbledStatus(GrblError):
    """A status report a noisy line garbled: skipped, and the status asked again."""


@dataclass(frozen=True)
class Status:
    """One parsed status report: state and machine position [mm]."""

    state: str
    mpos_mm: tuple[float, float, float]


_STATUS = re.compile(r"^<([^|>]+)\|(.*)>$")


def parse_status(line: str, wco_mm: tuple[float, float, float] | None) -> tuple[Status, tuple]:
    """Parse ``<State|MPos:x,y,z|...>`` (or ``WPos`` with the last ``WCO``); fields in any order.

    Returns the status (positions as machine positions) and the work offset in force.
    """
    m = _STATUS.match(line.strip())
    if not m:
        raise GarbledStatus(f"grbl: not a status report: {line!r}")
    fields = dict(f.split(":", 1) for f in m.group(2).split("|") if ":" in f)
    try:
        if "WCO" in fields:
            wco_mm = _xyz(fields["WCO"])
        if "MPos" in fields:
            pos = _xyz(fields["MPos"])
        elif "WPos" in fields:
            offset = wco_mm or (0.0, 0.0, 0.0)
            pos = tuple(w + o for w, o in zip(_xyz(fields["WPos"]), offset, strict=True))  # WPos+WCO
        else:
            raise GarbledStatus(f"grbl: status report without a position: {line!r}")
    except ValueError:
        raise GarbledStatus(f"grbl: garbled status report: {line!r}") from None
    return Status(m.group(1).split(":")[0], pos), wco_mm  # type: ignore[arg-type]


def _xyz(text: str) -> tuple[float, float, float]:
    """Three comma-separated numbers; anything else (a garbled byte) is a ValueError."""
    values = [float(v) for v in text.split(",")]
    if len(values) < 3 or not all(math.isfinite(v) for v in values):
        raise ValueError(text)
    return (values[0], values[1], values[2])


def open_serial(url: str, timeout_s: float = 0.05):
    """Open ``serial:///dev/ttyACM0?baud=115200`` or any pyserial URL (``loop://``, ``socket://``)."""
    try:
        import serial
    except ImportError as exc:  # pragma: no cover - pyserial is a dependency
        raise TrackError(f"pyserial is missing ({exc})") from None
    parsed = urlparse(url)
    baud = int(parse_qs(parsed.query).get("baud", ["115200"])[0])
    try:
        if parsed.scheme == "serial":
            return serial.Serial(parsed.path, baudrate=baud, timeout=timeout_s)
        return serial.serial_for_url(url.split("?")[0] if parsed.scheme == "loop" else url,
                                     baudrate=baud, timeout=timeout_s)
    except (serial.SerialException, ValueError) as exc:
        raise TrackError(f"cannot open track port {url}: {exc}") from None


class GrblTrack:
    """A 2D track driven by grbl 1.1 over a serial port.

    Args:
        url: the port (see :func:`open_serial`).
        track: bounds and speed; every setpoint is checked against the bounds.
        poll_hz: status polling rate while moving.
        clock: the host clock that timestamps feedback rows (Unix seconds).
    """

    def __init__(self, url: str, track: TrackConfig, *, poll_hz: float = POLL_HZ,
                 clock: Callable[[], float] = time.time) -> None:
        self.url = url
        self.track = track
        self.poll_hz = poll_hz
        self.clock = clock
        self.port = open_serial(url)
        self.settings: dict[str, str] = {}
        self._wco: tuple[float, float, float] | None = None
        self._buffer = b""
        self.position_m: tuple[float, float] = (0.0, 0.0)
        self.garbled_reports = 0  # status reports skipped because a byte was garbled

    # ---------------------------------------------------------------- lines
    def _readline(self, timeout_s: float) -> str | None:
        end = time.monotonic() + timeout_s
        while True:
            if b"\n" in self._buffer:
                line, self._buffer = self._buffer.split(b"\n", 1)
                text = line.decode("ascii", "replace").strip()
                if text:
                    return text
                continue
            if time.monotonic() > end:
                return None
            try:
                chunk = self.port.read(256)
            except OSError as exc:
                raise GrblError(f"grbl: serial link lost ({exc})") from None
            self._buffer += chunk

    def _write(self, data: bytes) -> None:
        try:
            self.port.write(data)
            self.port.flush()
        except OSError as exc:
            raise GrblError(f"grbl: serial link lost ({exc})") from None

    def _check(self, line: str) -> None:
        if line.startswith("error:"):
            code = int(line.split(":")[1])
            raise GrblError(f"grbl error:{code}: {GRBL_ERRORS.get(code, 'unknown error')}")
        if line.startswith("ALARM:"):
            code = int(line.split(":")[1])
            raise GrblError(f"grbl ALARM:{code}: {GRBL_ALARMS.get(code, 'unknown alarm')}")

    def command(self, line: str, timeout_s: float = LINE_TIMEOUT_S) -> list[str]:
        """Send one line and collect what comes back up to its ``ok``."""
        self._write((line + "\n").encode("ascii"))
        got: list[str] = []
        while True:
            reply = self._readline(timeout_s)
            if reply is None:
                raise GrblError(f"grbl: no answer to {line!r} within {timeout_s} s")
            self._check(reply)
            if reply == "ok":
                return got
            if not reply.startswith("<"):
                got.append(reply)

    # -------------------------------------------------------------- session
    def connect(self) -> None:
        """Reset, wait for the ``Grbl 1.1`` greeting, read ``$$``, set mm and absolute mode."""
        self._write(b"\x18")
        end = time.monotonic() + GREETING_TIMEOUT_S
        while True:
            line = self._readline(max(0.0, end - time.monotonic()))
            if line is None:
                raise GrblError(f"grbl: no 'Grbl 1.1' greeting on {self.url}")
            if line.startswith("Grbl 1.1"):
                break
            if line.startswith("ALARM:"):  # an alarm from before the reset: say what it was
                self._check(line)
        for line in self.command("$$"):
            if line.startswith("$") and "=" in line:
                key, value = line.split("=", 1)
                self.settings[key] = value.split()[0]
        self._check_travel()
        self._check_units_and_rates()
        self.command("G21 G90")
        self._wco = self._work_offset()
        self.position_m = self.poll()

    def _work_offset(self) -> tuple[float, float, float]:
        """The work offset in force after a reset, WCO = G54 + G92 [mm], from ``$#``.

        Needed when the board reports work positions (``$10=0``): grbl sends WCO
        only now and then, and until it does a WPos cannot be turned into a
        machine position. (A reset selects G54.)
        """
        offsets: dict[str, tuple[float, ...]] = {}
        for line in self.command("$#"):
            m = re.match(r"\[(G54|G92):([-0-9.,]+)", line)
            if m:
                offsets[m.group(1)] = tuple(float(v) for v in m.group(2).split(","))
        g54, g92 = offsets.get("G54", (0.0,) * 3), offsets.get("G92", (0.0,) * 3)
        return (g54[0] + g92[0], g54[1] + g92[1], g54[2] + g92[2])

    def _check_travel(self) -> None:
        """Refuse track bounds beyond grbl's own maximum travel ($130 for X, $131 for Y)."""
        for key, axis, (lo, hi) in (("$130", "x", self.track.x), ("$131", "y", self.track.y)):
            if key not in self.settings:
                continue
            travel_m = float(self.settings[key]) / 1000.0
            if lo < -1e-9 or hi > travel_m + 1e-9:
                raise GrblError(f"track.{axis} [{lo}, {hi}] m exceeds grbl's travel "
                                f"{key}={self.settings[key]} mm (0 to {travel_m:g} m)")

    def _check_units_and_rates(self) -> None:
        """Refuse reports in inches ($13=1) and a max rate ($110, $111) below the scan speed."""
        if self.settings.get("$13", "0").strip() == "1":
            raise GrblError("grbl reports positions in inches ($13=1); rlsar works in mm: send $13=0")
        speed = self.track.speed_mm_min
        for key, axis in (("$110", "X"), ("$111", "Y")):
            if key in self.settings and float(self.settings[key]) < speed:
                raise GrblError(
                    f"grbl's {axis} max rate {key}={self.settings[key]} mm/min is below "
                    f"track.speed_mm_min = {speed:g}: grbl would fly slower than the scan assumes; "
                    f"raise {key} or lower the speed")

    def poll(self) -> tuple[float, float]:
        """Ask for one status report and return the antenna (x, y) [m]."""
        status = self._status()
        return (status.mpos_mm[0] / 1000.0, status.mpos_mm[1] / 1000.0)

    def _status(self) -> Status:
        """One status report; a lost or garbled one is asked for again until ``LINE_TIMEOUT_S``."""
        self._write(b"?")
        end = time.monotonic() + LINE_TIMEOUT_S
        while True:
            now = time.monotonic()
            if now >= end:
                raise GrblError(f"grbl: no status report within {LINE_TIMEOUT_S:g} s (link lost?)")
            line = self._readline(min(STATUS_RETRY_S, end - now))
            if line is None:  # the "?" or its answer was lost on the line: ask again
                self._write(b"?")
                continue
            self._check(line)
            if not line.startswith("<") and ("Pos:" in line or line.endswith(">")):
                self.garbled_reports += 1  # a report whose first byte was garbled
                self._write(b"?")
                continue
            if line.startswith("<"):
                try:
                    status, self._wco = parse_status(line, self._wco)
                except GarbledStatus:  # a noisy line: skip it and ask again, within the deadline
                    self.garbled_reports += 1
                    self._write(b"?")
                    continue
                if status.state.startswith("Alarm"):
                    raise GrblError("grbl: in alarm state (unlock with $X after checking the track)")
                return status

    def hold(self) -> None:
        """Feed hold: stop the motion now (``!``); errors while stopping are ignored."""
        try:
            self.port.write(b"!")
            self.port.flush()
        except OSError:
            pass

    def move_to(self, x: float, y: float, speed_mm_min: float,
                on_feedback: Callable[[float, float, float], None]) -> None:
        """Move in a straight line to (x, y) [m], reporting (t, x, y) rows until Idle there.

        Raises:
            TrackError: the setpoint is out of bounds (nothing is sent).
            GrblError: grbl reported an error or alarm, or stopped answering
                (a feed hold has been sent).
        """
        self.track.require(x, y)
        try:
            # G53: the setpoint in machine coordinates, the frame of MPos and of the track, so a
            # work offset (G54, G92) on the board changes nothing (docs/formats.md, frames)
            self.command(f"G53 G1 X{x * 1000:.3f} Y{y * 1000:.3f} F{speed_mm_min:.1f}")
            period = 1.0 / self.poll_hz
            while True:
                t = self.clock()
                status = self._status()
                px, py = status.mpos_mm[0] / 1000.0, status.mpos_mm[1] / 1000.0
                self.position_m = (px, py)
                on_feedback(t, px, py)
                if status.state == "Idle" and abs(px - x) <= ARRIVAL_TOLERANCE_M and \
                        abs(py - y) <= ARRIVAL_TOLERANCE_M:
                    return
                time.sleep(max(0.0, period - (self.clock() - t)))
        except TrackError:
            self.hold()
            raise

    def close(self) -> None:
        """Close the port."""
        try:
            self.port.close()
        except OSError:
            pass
