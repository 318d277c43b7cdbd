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
from collections.abc import Callable, Iterator

from rlsar.config import TrackConfig
from rlsar.devices.grbl_protocol import (
    GRBL_ALARMS,
    GRBL_ERRORS,
    STATE_HELP,
    GarbledStatus,
    GrblError,
    NoReply,
    Status,
    open_serial,
    parse_status,
)
from rlsar.errors import TrackError

__all__ = ["GRBL_ALARMS", "GRBL_ERRORS", "GarbledStatus", "GrblError", "GrblTrack", "Status",
           "open_serial", "parse_status"]

POLL_HZ = 10.0  # [Hz] status polling while moving (grbl wiki: 5 Hz recommended, 10 Hz works)
ARRIVAL_TOLERANCE_M = 0.0005  # [m] Idle within this of the setpoint counts as arrived
GREETING_TIMEOUT_S = 5.0
LINE_TIMEOUT_S = 5.0
STATUS_RETRY_S = 0.5  # [s] a status report not answered within this is asked for again
MOVE_MARGIN = 1.5  # a move may take this many times its planned duration before it is a fault
MOVE_SLACK_S = 3.0  # [s] plus this, for the status round trips and a slow start
HOMING_SEARCH_SCALE = 1.5  # grbl searches up to 1.5 × $130/$131 for a switch (HOMING_AXIS_SEARCH_SCALAR)
HOMING_LOCATE_SCALE = 5.0  # and up to 5 × $27 pull-off at the locate feed (HOMING_AXIS_LOCATE_SCALAR)
DEFAULT_ACCEL_MM_S2 = 10.0  # grbl's default $120/$121, used where the board does not report one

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
        self.version = ""  # from the greeting, e.g. "1.1h"
        self.build_options = ""  # the option letters of $I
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
                raise NoReply(f"grbl: no answer to {line!r} within {timeout_s} s")
            self._check(reply)
            if reply == "ok":
                return got
            if not reply.startswith("<"):
                got.append(reply)

    def query(self, line: str, timeout_s: float = LINE_TIMEOUT_S) -> list[str]:
        """A read-only command (``$$``, ``$I``, ``$#``), asked once more if its ``ok`` never came.

        A garbled byte on the line can eat the ``ok`` (grbl-sim does it under
        load; a noisy USB cable can too); asking a read-only question again is
        harmless, where a motion command must not be repeated.
        """
        try:
            return self.command(line, timeout_s)
        except NoReply:
            self._buffer = b""
            return self.command(line, timeout_s)

    # -------------------------------------------------------------- session
    def connect(self) -> None:
        """Reset, read ``$$`` and ``$I``, check them against the track, home if asked, set mm/absolute.

        Raises:
            GrblError: one line naming the setting or state to change, when the
                board cannot scan as configured (nothing has moved).
        """
        self.inspect()
        problems = self.setting_problems()
        if problems:
            raise GrblError(problems[0])
        self._check_state_and_home()
        self.command("G21 G90")
        self._wco = self._work_offset()
        self.position_m = self.poll()

    def inspect(self) -> None:
        """Reset and read the settings (``$$``) and build options (``$I``); nothing is checked."""
        self.reset()
        for line in self.query("$$"):
            if line.startswith("$") and "=" in line:
                key, value = line.split("=", 1)
                self.settings[key] = value.split()[0]
        self.build_options = self._build_options()

    def setting_problems(self) -> list[str]:
        """Every way the board's settings contradict the configuration, one line each."""
        problems = [*self._unit_and_rate_problems(), *self._travel_problems()]
        if self.track.home and not self.homing_enabled:
            problems.append("track.home = true but homing is disabled on the board ($22=0): enable "
                            "it with $22=1 (limit switches fitted) or set track.home = false")
        return problems

    def reset(self) -> None:
        """Soft-reset the board (Ctrl-X) and wait for its ``Grbl 1.1`` greeting."""
        self._write(b"\x18")
        end = time.monotonic() + GREETING_TIMEOUT_S
        while True:
            line = self._readline(max(0.0, end - time.monotonic()))
            if line is None:
                raise GrblError(f"grbl: no 'Grbl 1.1' greeting on {self.url}")
            if line.startswith("Grbl 1.1"):
                self.version = line.split()[1]
                return
            if line.startswith("ALARM:"):  # an alarm from before the reset: say what it was
                self._check(line)

    def _build_options(self) -> str:
        """The compile-time option letters of ``$I`` (``[OPT:VZ,15,128]`` → ``"VZ"``)."""
        for line in self.query("$I"):
            m = re.match(r"\[OPT:([A-Z+*]*)", line)
            if m:
                return m.group(1)
        return ""

    def _setting(self, key: str, default: float) -> float:
        try:
            return float(self.settings[key])
        except (KeyError, ValueError):
            return default

    @property
    def work_offset_mm(self) -> tuple[float, float, float]:
        """The work offset in force, G54 + G92 [mm] (moves are G53: it does not move the track)."""
        return self._wco or (0.0, 0.0, 0.0)

    @property
    def homing_enabled(self) -> bool:
        """``$22=1``: grbl has a homing cycle, starts locked in Alarm and soft limits may be on."""
        return self.settings.get("$22", "0") == "1"

    def machine_space_m(self, axis: int) -> tuple[float, float]:
        """The machine positions [m] grbl can reach on one axis (0: X, 1: Y).

        After homing, grbl sets the switch position to 0 and the travel is
        negative, −``$130``…0, unless the firmware was built with
        HOMING_FORCE_SET_ORIGIN (``Z`` in ``$I``'s options). Without homing,
        0 is wherever the carriage stood at power-up and the travel is taken
        as 0…``$130``.
        """
        travel = self._setting(("$130", "$131")[axis], math.inf) / 1000.0
        if self.homing_enabled and "Z" not in self.build_options:
            return (-travel, 0.0)
        return (0.0, travel)

    def _travel_problems(self) -> Iterator[str]:
        """Track bounds that, through ``track.machine_origin``, leave grbl's machine space."""
        for i, (key, axis, (lo, hi)) in enumerate((("$130", "x", self.track.x),
                                                   ("$131", "y", self.track.y))):
            if key not in self.settings:
                continue
            m_lo, m_hi = self.machine_space_m(i)
            origin = self.track.machine_origin[i]
            if lo + origin < m_lo - 1e-9 or hi + origin > m_hi + 1e-9:
                hint = (f"set track.machine_origin {axis} to {m_lo - lo:g}" if hi - lo <= m_hi - m_lo
                        else f"raise {key}")
                homed = ", negative after homing ($22=1)" if m_lo < 0 else ""
                yield (
                    f"track.{axis} [{lo:g}, {hi:g}] m with track.machine_origin {axis} = {origin:g} m "
                    f"is machine {axis} [{lo + origin:g}, {hi + origin:g}] m, outside grbl's travel "
                    f"[{m_lo:g}, {m_hi:g}] m ({key}={self.settings[key]} mm{homed}): {hint}")

    def _unit_and_rate_problems(self) -> Iterator[str]:
        """Reports in inches ($13=1) and a max rate ($110, $111) below the scan speed."""
        if self.settings.get("$13", "0").strip() == "1":
            yield "grbl reports positions in inches ($13=1); rlsar works in mm: send $13=0"
        speed = self.track.speed_mm_min
        for key, axis in (("$110", "X"), ("$111", "Y")):
            if key in self.settings and float(self.settings[key]) < speed:
                yield (
                    f"grbl's {axis} max rate {key}={self.settings[key]} mm/min is below "
                    f"track.speed_mm_min = {speed:g}: grbl would fly slower than the scan assumes; "
                    f"raise {key} or lower the speed")

    def _check_state_and_home(self) -> None:
        """Home when ``track.home`` asks; refuse Alarm, Door, Check and Sleep with what to do."""
        state = self._status().state
        if self.track.home:
            self.home()
            state = self._status().state
        elif state.startswith("Alarm") and self.homing_enabled:
            raise GrblError("grbl is locked in Alarm until homed (homing is on, $22=1): set "
                            "track.home = true to run $H at connect, or home ($H) or unlock ($X) "
                            "the board yourself after checking the track")
        if state != "Idle":
            help_ = STATE_HELP.get(state.split(":")[0], "reset the board")
            raise GrblError(f"grbl: cannot scan from state {state}: {help_}")

    def homing_timeout_s(self) -> float:
        """The longest a homing cycle ($H) may take [s]: search and locate on both axes, doubled."""
        seek = self._setting("$25", 500.0) / 60.0  # [mm/s]
        locate = self._setting("$24", 25.0) / 60.0
        pull_off = self._setting("$27", 1.0)
        travel = max(self._setting("$130", 200.0), self._setting("$131", 200.0))
        one = HOMING_SEARCH_SCALE * travel / seek + 2 * HOMING_LOCATE_SCALE * pull_off / locate
        return MOVE_MARGIN * 2 * one + MOVE_SLACK_S

    def home(self) -> None:
        """Run grbl's homing cycle (``$H``) and wait for it; a cycle that overruns is reset."""
        timeout = self.homing_timeout_s()
        try:
            self.command("$H", timeout_s=timeout)
        except GrblError as exc:
            if "no answer" in str(exc):
                self._write(b"\x18")  # a reset is the only way to stop a homing cycle
                raise GrblError(f"grbl: homing ($H) did not finish within {timeout:.0f} s; the cycle "
                                f"was reset (check the limit switches and $23/$24/$25/$27)") from None
            raise GrblError(f"grbl: homing ($H) failed: {exc}") from None

    def _work_offset(self) -> tuple[float, float, float]:
        """The work offset in force after a reset, WCO = G54 + G92 [mm], from ``$#``.

        Needed when the board reports work positions (``$10=0``): grbl sends WCO
        only now and then, and until it does a WPos cannot be turned into a
        machine position. (A reset selects G54.)
        """
        offsets: dict[str, tuple[float, ...]] = {}
        for line in self.query("$#"):
            m = re.match(r"\[(G54|G92):([-0-9.,]+)", line)
            if m:
                offsets[m.group(1)] = tuple(float(v) for v in m.group(2).split(","))
        g54, g92 = offsets.get("G54", (0.0,) * 3), offsets.get("G92", (0.0,) * 3)
        return (g54[0] + g92[0], g54[1] + g92[1], g54[2] + g92[2])

    def poll(self) -> tuple[float, float]:
        """Ask for one status report and return the antenna (x, y) in track coordinates [m]."""
        return self._track_position(self._status())

    def _track_position(self, status: Status) -> tuple[float, float]:
        return self.track.from_machine(status.mpos_mm[0] / 1000.0, status.mpos_mm[1] / 1000.0)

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
                return status

    def move_timeout_s(self, length_mm: float, speed_mm_min: float) -> float:
        """The longest a straight move may take [s]: its planned time (cruise plus ramps), with margin."""
        accel = min(self._setting("$120", DEFAULT_ACCEL_MM_S2), self._setting("$121", DEFAULT_ACCEL_MM_S2))
        speed = speed_mm_min / 60.0  # [mm/s]
        planned = length_mm / speed + 2 * speed / max(accel, 1e-6)
        return MOVE_MARGIN * planned + MOVE_SLACK_S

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

        The wait is bounded by :meth:`move_timeout_s`; Hold and Door are waited
        out within it (an operator may resume with ``~``), Check, Sleep and
        Alarm end the move at once.

        Raises:
            TrackError: the setpoint is out of bounds (nothing is sent).
            GrblError: grbl reported an error or alarm, stopped answering, or the
                move did not arrive in time (a feed hold has been sent).
        """
        self.track.require(x, y)
        try:
            length_mm = 1000.0 * math.hypot(x - self.position_m[0], y - self.position_m[1])
            deadline = time.monotonic() + self.move_timeout_s(length_mm, speed_mm_min)
            mx, my = self.track.to_machine(x, y)
            # G53: the setpoint in machine coordinates, the frame of MPos, so a work offset (G54,
            # G92) on the board changes nothing; track.machine_origin maps it (docs/hardware.md)
            self.command(f"G53 G1 X{mx * 1000:.3f} Y{my * 1000:.3f} F{speed_mm_min:.1f}")
            period = 1.0 / self.poll_hz
            while True:
                t = self.clock()
                status = self._status()
                px, py = self._track_position(status)
                self.position_m = (px, py)
                on_feedback(t, px, py)
                state = status.state.split(":")[0]
                if state == "Idle" and abs(px - x) <= ARRIVAL_TOLERANCE_M and \
                        abs(py - y) <= ARRIVAL_TOLERANCE_M:
                    return
                if state in ("Alarm", "Check", "Sleep"):
                    raise GrblError(f"grbl: the move to ({x:.3f}, {y:.3f}) m stopped in state "
                                    f"{status.state}: {STATE_HELP[state]}")
                if time.monotonic() > deadline:
                    raise GrblError(
                        f"grbl: the move to ({x:.3f}, {y:.3f}) m did not arrive within "
                        f"{self.move_timeout_s(length_mm, speed_mm_min):.1f} s (state {status.state} "
                        f"at ({px:.3f}, {py:.3f}) m; {STATE_HELP.get(state, 'check the track')})")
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
