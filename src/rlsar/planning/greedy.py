"""An information-driven planner that needs no training (beyond the thesis, §3.3's goal).

Each step it scores straight scans from the antenna to candidate setpoints
by the expected gain in the unconverged tags' information per metre flown,
and takes the best: the drop of each tag's horizontal DoP (eq. 3.11–3.12)
from the reads the scan is expected to give, plus, for each axis of a tag's
box still wider than eq. 3.13 allows, the well-lit aperture the scan adds
*along that axis*, since the box shrinks when new aperture extends around
the tag in that direction; aperture over ground already flown counts less.
The terms are :func:`~rlsar.planning.candidates.scan_terms`'.
"""

from __future__ import annotations

import numpy as np

from rlsar.config import Settings
from rlsar.planner import PlannerState
from rlsar.planning.candidates import (
    candidate_grid,
    candidate_setpoints,
    open_located,
    scan_samples,
    scan_terms,
)


class GreedyPlanner:
    """Best expected information gain per metre (``--planner greedy``, alias ``info``)."""

    name = "greedy"

    def __init__(self) -> None:
        self._grid = np.zeros((0, 2))
        self._flown = np.zeros((0, 2))

    def reset(self, settings: Settings, *, rng: np.random.Generator) -> None:
        """Lay the candidate grid over the track."""
        self._grid = candidate_grid(settings)
        self._flown = np.zeros((0, 2))

    def next_setpoint(self, state: PlannerState) -> tuple[float, float]:
        """The candidate with the highest expected gain per metre; its ground counts as flown."""
        best = self.choose(state)
        if open_located(state):
            self.flew(state.antenna, best)  # (the sweep before any tag is located never counted)
        return best

    def flew(self, start: tuple[float, float], end: tuple[float, float]) -> None:
        """Count the straight scan from ``start`` to ``end`` as ground flown (aperture it has)."""
        self._flown = np.vstack([self._flown, scan_samples(start, end)])

    def choose(self, state: PlannerState) -> tuple[float, float]:
        """The candidate with the highest expected gain per metre, nothing recorded (an expert's label)."""
        antenna = np.asarray(state.antenna, dtype=float)
        if not open_located(state):  # nothing located yet to aim at: sweep to the farthest corner
            corners = self._grid[[0, -1]]
            far = corners[np.argmax(np.linalg.norm(corners - antenna, axis=1))]
            return (float(far[0]), float(far[1]))
        candidates = candidate_setpoints(state, self._grid)
        best = candidates[int(np.argmax(scan_terms(state, candidates, self._flown).score))]
        return (float(best[0]), float(best[1]))
