"""When a grbl move is over: arrived, faulted, stalled or held too long (the move watchdog).

A move takes as long as it takes. It is given up only when grbl stops making
progress: its reported position unchanged for ``[track] stall_s`` while it is
not held. A feed hold or an open safety door is waited out for up to
``[track] hold_max_s``, and the operator's side is told once when the hold
starts and once when it ends. Check, Sleep and Alarm end the move at once.
"""

from __future__ import annotations

from collections.abc import Callable

from rlsar.config import TrackConfig
from rlsar.devices.grbl_protocol import STATE_HELP, GrblError, Status

ARRIVAL_TOLERANCE_M = 0.0005  # [m] Idle within this of the setpoint counts as arrived
HELD_STATES = ("Hold", "Door")  # an operator's pause: waited out
STOPPED_STATES = ("Alarm", "Check", "Sleep")  # grbl will not finish the move: a fault at once


class MoveWatch:
    """Judges each status report of one straight move to ``target`` [m, track frame].

    Args:
        track: ``stall_s`` and ``hold_max_s`` come from here.
        target: the setpoint (x, y) [m].
        notice: told, once each, that the track is held and that it moves again.
    """

    def __init__(self, track: TrackConfig, target: tuple[float, float],
                 notice: Callable[[str], None]) -> None:
        self.track = track
        self.target = target
        self.notice = notice
        self.last_mpos: tuple[float, float, float] | None = None
        self.moved_at: float | None = None  # [s, monotonic] when the position last changed
        self.held_since: float | None = None
        self.held_at: tuple[float, float, float] | None = None  # MPos [mm] in the last held report

    def arrived(self, status: Status, position: tuple[float, float], now: float) -> bool:
        """True once grbl is Idle at the target; raises GrblError when the move is over without it."""
        (x, y), (px, py), state = self.target, position, status.state
        if self.moved_at is None:
            self.moved_at = now
        if state == "Idle" and abs(px - x) <= ARRIVAL_TOLERANCE_M and \
                abs(py - y) <= ARRIVAL_TOLERANCE_M:
            self._released()
            return True
        if state in STOPPED_STATES:
            raise GrblError(f"grbl: the move to ({x:.3f}, {y:.3f}) m stopped in state "
                            f"{state}: {STATE_HELP[state]}")
        if state in HELD_STATES:
            self._held(state, status, position, now)
            self.moved_at = now  # the stall clock starts again when the hold ends
            return False
        if self.held_since is not None and status.mpos_mm != self.held_at:
            self._released()  # moving again; a report between two held ones that moved nothing is not
        if status.mpos_mm != self.last_mpos:
            self.last_mpos, self.moved_at = status.mpos_mm, now
        elif now - self.moved_at > self.track.stall_s:
            raise GrblError(
                f"grbl: the move to ({x:.3f}, {y:.3f}) m made no progress for "
                f"{self.track.stall_s:g} s (track.stall_s; state {state} at ({px:.3f}, "
                f"{py:.3f}) m): {STATE_HELP.get(state, 'check the track')}")
        return False

    def _held(self, state: str, status: Status, position: tuple[float, float], now: float) -> None:
        (x, y), (px, py) = self.target, position
        self.held_at = status.mpos_mm  # where the carriage came to rest (it decelerates in Hold)
        if self.held_since is None:
            self.held_since = now
            self.notice(f"the track is held ({state}) at ({px:.3f}, {py:.3f}) m: "
                        f"{STATE_HELP[state]}; waiting up to {self.track.hold_max_s:g} s "
                        f"(track.hold_max_s)")
        elif now - self.held_since > self.track.hold_max_s:
            raise GrblError(
                f"grbl: the track was held ({state}) for more than {self.track.hold_max_s:g} s "
                f"(track.hold_max_s) at ({px:.3f}, {py:.3f}) m on the way to ({x:.3f}, {y:.3f}) m: "
                f"{STATE_HELP[state]}, then scan again")

    def _released(self) -> None:
        if self.held_since is not None:
            self.held_since = None
            self.notice("the track is moving again")
