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

from rlsar.config import TrackConfig
from rlsar.devices.grbl_board import BoardSettings
from rlsar.devices.grbl_move import MoveWatch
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
GREETING_TIMEOUT_S = 5.0
LINE_TIMEOUT_S = 5.0
STATUS_RETRY_S = 0.5  # [s] a status report not answered within this is asked for again
START_TOLERANCE_M = 0.0005  # [m] a carriage this far outside the bounds still counts as inside
HALT_TIMEOUT_S = 10.0  # [s] a halt waits this long for the carriage to decelerate in its hold

class GrblTrack:
    """A 2D track driven by grbl 1.1 over a serial port.

    Args:
        url: the port (see :func:`open_serial`).
        track: bounds and speed; every setpoint is checked against the bounds.
        poll_hz: status polling rate while moving.
        clock: the host clock that timestamps feedback rows (Unix seconds).
        on_notice: told, once each, what an operator is doing to a move that goes on:
            a feed hold or open door and its end, a changed feed override.
    """

    def __init__(self, url: str, track: TrackConfig, *, poll_hz: float = POLL_HZ,
                 clock: Callable[[], float] = time.time,
                 on_notice: Callable[[str], None] | None = None) -> None:
        self.url = url
        self.track = track
        self.poll_hz = poll_hz
        self.clock = clock
        self.on_notice = on_notice
        self.feed_override_pct = 100  # grbl's feed override, from the last Ov: field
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

    @property
    def work_offset_mm(self) -> tuple[float, float, float]:
        """The work offset in force, G54 + G92 [mm] (moves are G53: it does not move the track)."""
        return self._wco or (0.0, 0.0, 0.0)

    @property
    def board(self) -> BoardSettings:
        """The board's settings and build options as read at connect (``$$``, ``$I``)."""
        return BoardSettings(self.settings, self.build_options)

    def setting_problems(self) -> list[str]:
        """Every way the board's settings contradict the configuration, one line each."""
        return self.board.problems(self.track)

    def machine_space_m(self, axis: int) -> tuple[float, float]:
        """The machine positions [m] grbl can reach on one axis (0: X, 1: Y); see BoardSettings."""
        return self.board.machine_space_m(axis)

    @property
    def homing_enabled(self) -> bool:
        """``$22=1``: grbl has a homing cycle, starts locked in Alarm and soft limits may be on."""
        return self.board.homing_enabled

    def homing_timeout_s(self) -> float:
        """The longest a homing cycle ($H) may take [s] (BoardSettings.homing_timeout_s)."""
        return self.board.homing_timeout_s()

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
            raise GrblError(f"grbl: homing ($H) failed: {exc}; check that the limit switches are "
                            f"wired and closed at the ends ($5 inverts them, $23 sets the homing "
                            f"direction), unlock with $X and home again with $H, or set "
                            f"track.home = false to scan without homing") from None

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
        self.position_m = self._track_position(self._status())
        return self.position_m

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

    def hold(self) -> None:
        """Feed hold: stop the motion now (``!``); errors while stopping are ignored."""
        try:
            self.port.write(b"!")
            self.port.flush()
        except OSError:
            pass

    def halt(self) -> str:
        """Stop and forget the move: feed hold, wait until the carriage stands, then clear grbl's buffer.

        A hold alone leaves the rest of the move in grbl's planner, for a later cycle start
        (``~``) to fly unwatched. Once grbl reports ``Hold:0`` (standing) a soft reset empties
        it and keeps the position (no alarm for a reset standing in a hold). Errors are
        swallowed: this is the fault path. Returns what was done, in words.
        """
        self.hold()
        deadline = time.monotonic() + HALT_TIMEOUT_S
        state = ""
        try:
            while time.monotonic() < deadline:
                status = self._status()
                state = status.state
                self.position_m = self._track_position(status)
                if status.state == "Idle" or status.standing_in_hold:
                    break
                if state != "Hold":  # Alarm, Door, Check, Sleep: grbl moves nothing
                    return f"track stopped in state {state}"
                time.sleep(1.0 / self.poll_hz)
            else:
                return f"track held (still {state} after {HALT_TIMEOUT_S:g} s; grbl's buffer kept)"
            self.reset()
            self.command("G21 G90")
            self._wco = self._work_offset()
            self.poll()
        except (TrackError, OSError) as exc:
            return f"feed hold sent; the board did not confirm it ({exc})"
        return "track held and grbl's buffer cleared"

    def _notice(self, message: str) -> None:
        if self.on_notice is not None:
            self.on_notice(message)

    def _note_override(self, status: Status) -> None:
        """Report a changed feed override (``Ov:``): the move goes on, slower or faster."""
        if status.feed_override is not None and status.feed_override != self.feed_override_pct:
            self.feed_override_pct = status.feed_override
            self._notice(f"grbl's feed override is now {status.feed_override} %: the track moves "
                         f"at {status.feed_override} % of the scan speed")

    def require_speed(self, speed_mm_min: float, where: str = "setpoint") -> None:
        """Refuse a speed grbl cannot fly: slower than ``[track] min_speed_mm_min`` or not finite."""
        low = self.track.min_speed_mm_min
        if not (math.isfinite(speed_mm_min) and speed_mm_min >= low):
            raise TrackError(f"{where}: speed {speed_mm_min:g} mm/min is below the slowest the track "
                             f"flies, track.min_speed_mm_min = {low:g} mm/min")

    def move_to(self, x: float, y: float, speed_mm_min: float,
                on_feedback: Callable[[float, float, float], None]) -> None:
        """Move in a straight line to (x, y) [m], reporting (t, x, y) rows until Idle there.

        A move takes as long as it takes: it is given up only when its
        position stops changing for ``[track] stall_s`` while grbl is not held
        (or when grbl stops answering). Hold and Door are waited out for up to
        ``[track] hold_max_s``, with :attr:`on_notice` told once; Check, Sleep
        and Alarm end the move at once.

        Raises:
            TrackError: the setpoint or the carriage is out of bounds, or the
                speed is too slow (nothing is sent).
            GrblError: grbl reported an error or alarm, stopped answering, made
                no progress, or stayed held too long (a feed hold has been sent).
        """
        self.track.require(x, y)
        self.require_speed(speed_mm_min)
        try:
            start = self._track_position(self._status())
            self.position_m = start
            if not self.track.contains(*start, tol=START_TOLERANCE_M):
                raise TrackError(
                    f"the carriage is at ({start[0]:.4f}, {start[1]:.4f}) m, outside the track "
                    f"bounds x [{self.track.x[0]:g}, {self.track.x[1]:g}], y [{self.track.y[0]:g}, "
                    f"{self.track.y[1]:g}] m: jog it inside (or fix track.machine_origin) before "
                    f"scanning; nothing was moved")
            mx, my = self.track.to_machine(x, y)
            # G53: the setpoint in machine coordinates, the frame of MPos, so a work offset (G54,
            # G92) on the board changes nothing; track.machine_origin maps it (docs/hardware.md)
            self.command(f"G53 G1 X{mx * 1000:.3f} Y{my * 1000:.3f} F{speed_mm_min:.1f}")
            self._follow(x, y, on_feedback)
        except TrackError:
            self.hold()
            raise

    def _follow(self, x: float, y: float, on_feedback: Callable[[float, float, float], None]) -> None:
        """Poll a move until Idle at (x, y) [m], each report judged by a :class:`MoveWatch`."""
        period = 1.0 / self.poll_hz
        watch = MoveWatch(self.track, (x, y), self._notice)
        while True:
            t = self.clock()
            status = self._status()
            px, py = self._track_position(status)
            self.position_m = (px, py)
            on_feedback(t, px, py)
            self._note_override(status)
            if watch.arrived(status, (px, py), time.monotonic()):
                return
            time.sleep(max(0.0, period - (self.clock() - t)))

    def close(self) -> None:
        """Close the port."""
        try:
            self.port.close()
        except OSError:
            pass
