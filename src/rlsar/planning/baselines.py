"""The thesis' baseline planners (§4.3): random setpoints and the exhaustive spiral."""

from __future__ import annotations

import numpy as np

from rlsar.config import Settings, TrackConfig
from rlsar.planner import PlannerState

SPIRAL_STEP_M = 0.1  # [m] inward offset per loop (thesis §4.3)


class RandomPlanner:
    """A uniformly random setpoint within the track bounds (thesis §4.3)."""

    name = "random"

    def __init__(self) -> None:
        self._rng = np.random.default_rng(0)
        self._track = TrackConfig()

    def reset(self, settings: Settings, *, rng: np.random.Generator) -> None:
        """Take the bounds and the random generator for a new session."""
        self._rng = rng
        self._track = settings.track

    def next_setpoint(self, state: PlannerState) -> tuple[float, float]:
        """A point drawn uniformly over the track."""
        (x0, x1), (y0, y1) = self._track.x, self._track.y
        return (float(self._rng.uniform(x0, x1)), float(self._rng.uniform(y0, y1)))


def spiral_corners(track: TrackConfig, step_m: float = SPIRAL_STEP_M) -> list[tuple[float, float]]:
    """Corners of the rectangular spiral of thesis §4.3, from the border inward, then out again.

    Loop k runs along the rectangle offset k·step from every bound,
    anticlockwise seen from above with x right and y front: up the left side,
    along the front, down the right side, then back along the rear to the
    first corner of the next loop, ``step`` further in.
    When the rectangle collapses at the centre the same corners are visited in
    reverse, back out to the border.
    """
    (x0, x1), (y0, y1) = track.x, track.y
    inward: list[tuple[float, float]] = []
    k = 0
    while True:
        o = k * step_m
        lx, hx, ly, hy = x0 + o, x1 - o, y0 + o, y1 - o
        if hx - lx < -1e-9 or hy - ly < -1e-9:
            break
        loop = [(lx, ly), (lx, hy), (hx, hy), (hx, ly)]
        inward += loop
        k += 1
    inward = [(round(x, 9), round(y, 9)) for x, y in inward]
    # drop repeated corners where a collapsed rectangle degenerates to a line or point
    cleaned = [p for i, p in enumerate(inward) if i == 0 or p != inward[i - 1]]
    return cleaned + cleaned[-2::-1]


class SpiralPlanner:
    """The exhaustive rectangular spiral (thesis §4.3): one corner per step."""

    name = "spiral"

    def __init__(self) -> None:
        self._corners: list[tuple[float, float]] = []
        self._next = 0

    def reset(self, settings: Settings, *, rng: np.random.Generator) -> None:
        """Start a new spiral at the border of the track."""
        self._corners = spiral_corners(settings.track)
        self._next = 0

    def next_setpoint(self, state: PlannerState) -> tuple[float, float]:
        """The next corner of the spiral (it starts over once it is back at the border)."""
        corner = self._corners[self._next % len(self._corners)]
        self._next += 1
        return corner
