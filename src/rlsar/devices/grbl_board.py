"""A grbl board's settings (``$$``) and build options (``$I``), judged against the track config.

What the driver reads from the board at connect and what it concludes before
anything moves: the machine space the carriage can reach, the problems one
line each (inches, a max rate below the scan speed, a track beyond the
travel, homing asked for but off), and how long a homing cycle may take.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass

from rlsar.config import TrackConfig

HOMING_MARGIN = 1.5  # a homing cycle may take this many times its planned duration
HOMING_SLACK_S = 3.0  # [s] plus this, for the round trips and a slow start
HOMING_SEARCH_SCALE = 1.5  # grbl searches up to 1.5 × $130/$131 for a switch (HOMING_AXIS_SEARCH_SCALAR)
HOMING_LOCATE_SCALE = 5.0  # and up to 5 × $27 pull-off at the locate feed (HOMING_AXIS_LOCATE_SCALAR)


@dataclass(frozen=True)
class BoardSettings:
    """``$N`` values as grbl printed them, and the option letters of ``$I`` (``"VZ"``)."""

    values: dict[str, str]
    build_options: str = ""

    def number(self, key: str, default: float) -> float:
        """``$N`` as a number, or ``default`` where the board did not report it."""
        try:
            return float(self.values[key])
        except (KeyError, ValueError):
            return default

    @property
    def homing_enabled(self) -> bool:
        """``$22=1``: grbl has a homing cycle, starts locked in Alarm and soft limits may be on."""
        return self.values.get("$22", "0") == "1"

    def machine_space_m(self, axis: int) -> tuple[float, float]:
        """The machine positions [m] grbl can reach on one axis (0: X, 1: Y).

        After homing, grbl sets the switch position to 0 and the travel is
        negative, −``$130``…0, unless the firmware was built with
        HOMING_FORCE_SET_ORIGIN (``Z`` in ``$I``'s options). Without homing,
        0 is wherever the carriage stood at power-up and the travel is taken
        as 0…``$130``.
        """
        travel = self.number(("$130", "$131")[axis], math.inf) / 1000.0
        if self.homing_enabled and "Z" not in self.build_options:
            return (-travel, 0.0)
        return (0.0, travel)

    def problems(self, track: TrackConfig) -> list[str]:
        """Every way the settings contradict the track configuration, one line each."""
        problems = [*self._unit_and_rate_problems(track), *self._travel_problems(track)]
        if track.home and not self.homing_enabled:
            problems.append("track.home = true but homing is disabled on the board ($22=0): enable "
                            "it with $22=1 (limit switches fitted) or set track.home = false")
        return problems

    def _travel_problems(self, track: TrackConfig) -> Iterator[str]:
        """Track bounds that, through ``track.machine_origin``, leave grbl's machine space."""
        for i, (key, axis, (lo, hi)) in enumerate((("$130", "x", track.x), ("$131", "y", track.y))):
            if key not in self.values:
                continue
            m_lo, m_hi = self.machine_space_m(i)
            origin = track.machine_origin[i]
            if lo + origin < m_lo - 1e-9 or hi + origin > m_hi + 1e-9:
                needed_mm = 1000.0 * (hi - lo)
                hint = (f"set track.machine_origin {axis} to {m_lo - lo:g}" if hi - lo <= m_hi - m_lo
                        else f"send {key}={needed_mm:.0f} (the track's {hi - lo:g} m) or more, "
                             f"if the axis travels that far")
                homed = ", negative after homing ($22=1)" if m_lo < 0 else ""
                yield (
                    f"track.{axis} [{lo:g}, {hi:g}] m with track.machine_origin {axis} = {origin:g} m "
                    f"is machine {axis} [{lo + origin:g}, {hi + origin:g}] m, outside grbl's travel "
                    f"[{m_lo:g}, {m_hi:g}] m ({key}={self.values[key]} mm{homed}): {hint}")

    def _unit_and_rate_problems(self, track: TrackConfig) -> Iterator[str]:
        """Reports in inches ($13=1) and a max rate ($110, $111) below the scan speed."""
        if self.values.get("$13", "0").strip() == "1":
            yield "grbl reports positions in inches ($13=1); rlsar works in mm: send $13=0"
        speed = track.speed_mm_min
        for key, axis in (("$110", "X"), ("$111", "Y")):
            if key in self.values and self.number(key, math.inf) < speed:
                yield (
                    f"grbl's {axis} max rate {key}={self.values[key]} mm/min is below "
                    f"track.speed_mm_min = {speed:g}: grbl would fly slower than the scan assumes; "
                    f"raise {key} or lower the speed")

    def homing_timeout_s(self) -> float:
        """The longest a homing cycle ($H) may take [s]: search and locate on both axes, doubled."""
        seek = self.number("$25", 500.0) / 60.0  # [mm/s]
        locate = self.number("$24", 25.0) / 60.0
        pull_off = self.number("$27", 1.0)
        travel = max(self.number("$130", 200.0), self.number("$131", 200.0))
        one = HOMING_SEARCH_SCALE * travel / seek + 2 * HOMING_LOCATE_SCALE * pull_off / locate
        return HOMING_MARGIN * 2 * one + HOMING_SLACK_S
