"""Fixed trajectories and setpoints: the initial rectangle τ_init of thesis footnote 2, the setpoint grid."""

from __future__ import annotations

import numpy as np

from rlsar.config import TrackConfig
from rlsar.records import Move

TAU_INIT_INSET_M = 0.5  # [m] τ_init runs this far inside every track bound (thesis footnote 2)
SETPOINT_GRID = (5, 4)  # setpoints across x and y that the searching planners consider, border included


def tau_init(track: TrackConfig, offset_m: float = TAU_INIT_INSET_M) -> list[Move]:
    """The initial rectangle τ_init (thesis footnote 2): ``offset_m`` inside every bound.

    On the thesis track this is (0.5, 0.5) → (0.5, 1.5) → (2.5, 1.5) → (2.5, 0.5)
    → (0.5, 0.5), 6 m at the configured speed with the reader on. A track
    narrower than twice the offset gets an offset of a quarter of its size.
    """
    (x0, x1), (y0, y1) = track.x, track.y
    ox = min(offset_m, (x1 - x0) / 4)
    oy = min(offset_m, (y1 - y0) / 4)
    corners = [(x0 + ox, y0 + oy), (x0 + ox, y1 - oy), (x1 - ox, y1 - oy), (x1 - ox, y0 + oy),
               (x0 + ox, y0 + oy)]
    return [Move(x, y, track.speed_mm_min, True) for x, y in corners]


def setpoint_grid(track: TrackConfig, shape: tuple[int, int] = SETPOINT_GRID) -> list[tuple[float, float]]:
    """Candidate setpoints: ``shape`` points evenly across x and y of the track, border included."""
    (x0, x1), (y0, y1) = track.x, track.y
    return [(float(x), float(y)) for x in np.linspace(x0, x1, shape[0])
            for y in np.linspace(y0, y1, shape[1])]
