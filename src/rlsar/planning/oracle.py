"""The oracle expert: greedy's choice made on the true tag positions (beyond the thesis).

An expert for asymmetric imitation: it sees what no real session can, where
every open tag truly is, heard or not. It scores greedy's candidate scans
(:mod:`~rlsar.planning.candidates`) as if each open tag's estimate sat on its
truth; a tag not yet located counts as unseen (its DoP ``UNSEEN_DOP_FACTOR``
bounds, its box as wide as the terms allow), and the point above it is a
candidate. A student that sees only the session's belief learns what of the
oracle's choices the belief predicts. It runs in the simulator only.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from rlsar.config import Settings
from rlsar.errors import RlsarError
from rlsar.planner import PlannerState
from rlsar.planning.greedy import GreedyPlanner


class OraclePlanner:
    """Greedy on the truth (``--planner oracle``, ``train --imitate oracle``); simulation only."""

    name = "oracle"

    def __init__(self) -> None:
        self._greedy = GreedyPlanner()
        self._truth: dict[str, tuple[float, float, float]] | None = None

    def attach(self, session: Any) -> None:
        """Learn the scene's true tag positions from the simulated session."""
        from rlsar.sim.scanner import SimScanner

        if not isinstance(session.scanner, SimScanner):
            raise RlsarError("the oracle planner knows the scene: it runs in the simulator only "
                             "(rlsar simulate, rlsar evaluate, rlsar train --imitate)")
        self._truth = {t.epc: (t.x, t.y, t.z) for t in session.scanner.scene.tags}

    def reset(self, settings: Settings, *, rng: np.random.Generator) -> None:
        """Lay greedy's candidate grid over the track."""
        self._greedy.reset(settings, rng=rng)

    def next_setpoint(self, state: PlannerState) -> tuple[float, float]:
        """The best candidate on the truth; its ground counts as flown."""
        best = self.choose(state)
        self.flew(state.antenna, best)
        return best

    def choose(self, state: PlannerState) -> tuple[float, float]:
        """The best candidate on the truth, nothing recorded (an expert's label)."""
        return self._greedy.choose(self.true_state(state))

    def flew(self, start: tuple[float, float], end: tuple[float, float]) -> None:
        """Count the straight scan from ``start`` to ``end`` as ground flown."""
        self._greedy.flew(start, end)

    def true_state(self, state: PlannerState) -> PlannerState:
        """The state with every open tag's estimate moved onto its true position."""
        if self._truth is None:
            raise RlsarError("the oracle planner runs in the simulator only (rlsar simulate, "
                             "rlsar evaluate): it needs the simulated session")
        truth = self._truth
        moved = tuple(e if e.converged or e.epc not in truth else
                      dataclasses.replace(e, position=truth[e.epc]) for e in state.estimates)
        return dataclasses.replace(state, estimates=moved)
