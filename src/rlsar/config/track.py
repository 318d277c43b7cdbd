"""The ``[track]`` section: the 2D ceiling track's bounds, speed, frame and move watchdog."""

from __future__ import annotations

from dataclasses import dataclass

from rlsar.config.checks import Span, _coordinate, _increasing, _positive, _span
from rlsar.errors import ConfigError, TrackError

BOUND_TOLERANCE_M = 1e-9  # [m] rounding allowance at the track ends
GRBL_MIN_FEED_MM_MIN = 1.0  # [mm/min] grbl 1.1 raises any slower feed to this (MINIMUM_FEED_RATE)


@dataclass(frozen=True)
class TrackConfig:
    """The 2D ceiling track (thesis §3.2.1, footnote 1)."""

    x: Span = _span(0.0, 3.0)  # [m] antenna x bounds
    y: Span = _span(0.0, 2.0)  # [m] antenna y bounds
    antenna_z: float = 2.4  # [m] height of the antenna plane
    speed_mm_min: float = 1000.0  # [mm/min] scan speed (thesis footnote 2)
    machine_origin: Span = _span(0.0, 0.0)  # [m] grbl machine position (MPos) of track point (0, 0)
    home: bool = False  # run grbl's homing cycle ($H) at connect
    min_speed_mm_min: float = 10.0  # [mm/min] slower moves are refused (a 3 m line would take 5 h)
    stall_s: float = 10.0  # [s] a move whose position stops changing this long (not held) is a fault
    hold_max_s: float = 600.0  # [s] a feed hold or open door is waited out this long, then a fault
    # [m] the antenna's phase centre from the reported carriage position (x, y, z), as a site
    # calibration on surveyed tags measures it (rlsar calibrate site); z adds to antenna_z
    antenna_offset_m: tuple[float, ...] = (0.0, 0.0, 0.0)  # checked: three values

    def check(self) -> None:
        """Raise ConfigError, naming the key, if a value is out of range."""
        for key in ("x", "y", "machine_origin"):
            _coordinate(f"track.{key}", *getattr(self, key))
        _coordinate("track.antenna_z", self.antenna_z)
        if len(self.antenna_offset_m) != 3:
            raise ConfigError(f"track.antenna_offset_m: three offsets [x, y, z] in m, got "
                              f"{len(self.antenna_offset_m)}")
        _coordinate("track.antenna_offset_m", *self.antenna_offset_m)
        if any(abs(v) > 1.0 for v in self.antenna_offset_m):
            raise ConfigError(f"track.antenna_offset_m: {list(self.antenna_offset_m)} m; a phase "
                              f"centre more than 1 m from the carriage is a unit error (mm for m?)")
        _increasing("track.x", self.x)
        _increasing("track.y", self.y)
        if not self.min_speed_mm_min >= GRBL_MIN_FEED_MM_MIN:
            raise ConfigError(f"track.min_speed_mm_min: {self.min_speed_mm_min:g} mm/min is below "
                              f"grbl's slowest feed ({GRBL_MIN_FEED_MM_MIN:g} mm/min); set it to "
                              f"{GRBL_MIN_FEED_MM_MIN:g} or more")
        if not self.speed_mm_min >= self.min_speed_mm_min:
            raise ConfigError(f"track.speed_mm_min: {self.speed_mm_min:g} mm/min is below "
                              f"track.min_speed_mm_min = {self.min_speed_mm_min:g}; set it to "
                              f"{self.min_speed_mm_min:g} or more")
        _positive("track.stall_s", self.stall_s)
        _positive("track.hold_max_s", self.hold_max_s)

    def to_machine(self, x: float, y: float) -> tuple[float, float]:
        """Track (x, y) [m] as a grbl machine position [m] (docs/hardware.md, frames)."""
        return (x + self.machine_origin[0], y + self.machine_origin[1])

    def from_machine(self, mx: float, my: float) -> tuple[float, float]:
        """A grbl machine position [m] in track coordinates [m]."""
        return (mx - self.machine_origin[0], my - self.machine_origin[1])

    def contains(self, x: float, y: float, tol: float = BOUND_TOLERANCE_M) -> bool:
        """Whether (x, y) [m] lies within the track bounds, give or take ``tol`` [m]."""
        return (self.x[0] - tol <= x <= self.x[1] + tol) and (self.y[0] - tol <= y <= self.y[1] + tol)

    def require(self, x: float, y: float, where: str = "setpoint") -> None:
        """Refuse a setpoint outside the track bounds: it is never clamped.

        Raises:
            TrackError: naming the setpoint and the bounds.
        """
        if not self.contains(x, y):
            raise TrackError(
                f"{where} ({x:.4f}, {y:.4f}) m is outside the track bounds "
                f"x [{self.x[0]}, {self.x[1]}], y [{self.y[0]}, {self.y[1]}]"
            )
