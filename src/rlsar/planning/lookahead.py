"""Model-predictive planning on the session's own estimates (beyond the thesis).

The hindsight bound shows that where to scan is worth most under realistic
radio, and that its plans hold for reader draws it never saw
(docs/history.md). This planner asks the same question with what a real
session knows: before each step it puts every open tag where the localizer
now estimates it, simulates a scan to each candidate setpoint with the
session's reader model (:class:`~rlsar.sim.scanner.SimScanner` on that
imagined scene, the same random draws for every candidate), adds the
imagined reads to a detached copy of the session (its real reads kept,
:meth:`~rlsar.session.Session.fork`), and flies the candidate that localizes
the most tags (eq. 3.13) per metre; where none would, the one that shrinks
the open tags' regions most per metre. It needs the session, so the
simulator and ``rlsar run`` both attach it; the model costs one simulated
scan per candidate and step.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from rlsar.config import Settings
from rlsar.paths import setpoint_grid
from rlsar.planner import MIN_SCAN_M, PlannerState
from rlsar.records import Scene, SceneTag
from rlsar.sar.localizer import TagEstimate

SHRINK_WEIGHT = 0.25  # weight of the open tags' mean e-fold region shrink, against 1 per tag localized


class LookaheadPlanner:
    """The candidate scan that localizes most per metre in a model of the estimates (``lookahead``)."""

    name = "lookahead"
    simulation_only = False  # it models the scene from estimates: a real session can attach it

    def __init__(self) -> None:
        self._session: Any = None
        self._rng = np.random.default_rng(0)

    def attach(self, session: Any) -> None:
        """The session it plans for (its localizer is forked for every candidate)."""
        self._session = session

    def reset(self, settings: Settings, *, rng: np.random.Generator) -> None:
        """Take the round's randomness for the model's reader draws."""
        self._rng = rng

    def next_setpoint(self, state: PlannerState) -> tuple[float, float]:
        """The candidate with the best modelled gain per metre."""
        from rlsar.sim.scanner import SimScanner

        here = state.antenna
        candidates = [c for c in setpoint_grid(state.settings.track) if math.dist(here, c) >= MIN_SCAN_M]
        located = [e for e in state.estimates if not e.converged and e.position is not None]
        if self._session is None or not located:  # nothing to model: cover the most new ground
            return max(candidates, key=lambda c: math.dist(here, c))
        scene = Scene(tuple(SceneTag(e.epc, *e.position) for e in located))
        seed = int(self._rng.integers(2**63))
        model = SimScanner(scene, state.settings, rng=np.random.default_rng(seed), start=here)
        before = {e.epc: e for e in located}
        best, best_score = candidates[0], -math.inf
        for c in candidates:
            twin = self._session.fork(model.fork(np.random.default_rng(seed)), detached=True)
            twin.advance(c)
            gained = twin.converged - self._session.converged
            shrink = sum(_log_shrink(before[e.epc], e) for e in twin.estimates if e.epc in before)
            score = (gained + SHRINK_WEIGHT * shrink / len(located)) / math.dist(here, c)
            if score > best_score:
                best, best_score = c, score
        return best


def _log_shrink(old: TagEstimate, new: TagEstimate) -> float:
    """ln(volume before / after) of a tag's region (eq. 3.13's box); 0 if it did not shrink or is unknown."""
    old_volume, new_volume = math.prod(old.region), math.prod(new.region)
    if not (math.isfinite(old_volume) and math.isfinite(new_volume)) or new_volume <= 0:
        return 0.0
    return max(0.0, math.log(old_volume / new_volume))
