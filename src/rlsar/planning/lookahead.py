"""Model-predictive planning on what the session believes (beyond the thesis).

The hindsight bound shows that where to scan is worth most under realistic
radio, and that its plans hold for reader draws it never saw
(docs/history.md). This planner asks the same question with what a real
session knows. Before each step it draws ``DRAWS`` imagined scenes: every
open located tag is put at a point drawn uniformly inside its confidence
region (the box of ``[convergence] box``'s coverage around the estimate,
clipped to the localization volume and capped at ``MAX_SPREAD_M``). For each
candidate it simulates the scan there in every imagined scene with the
session's reader model (:class:`~rlsar.sim.scanner.SimScanner`; the same
scenes and reader draws for every candidate), adds the imagined reads to a
detached copy of the session (its real reads kept,
:meth:`~rlsar.session.Session.fork`), and flies the candidate that localizes
the most tags (eq. 3.13) per metre, averaged over the draws; where none
would, the one that shrinks the open tags' regions most per metre.

The candidates are the 5 × 4 setpoint grid and, for each of the
``NEAR_TAGS`` open tags nearest the antenna, two short scans: to the point
over the tag, and ``OVERSHOOT_M`` past it on the same line (the scan that
crosses over a tag gives the aperture on both sides, which its height
needs). One planning step costs ``DRAWS`` simulated scans per candidate.
Only the tags a candidate's scan sees within the reader pattern's
``MODEL_WEIGHT`` (cos^q off boresight, as the simulator's: within about 30°)
are read and localized in its model; the others, and the localized tags at
their estimates, still take their share of the reader's attempts. Where the
candidates' modelled tags times the draws would exceed ``MODEL_BUDGET``
(a large scene), the step draws fewer scenes, at least one, so that a step
costs about as much at 50 tags as at 15 (``benchmarks/bench_lookahead.py``).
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
from rlsar.sim.radio import pattern_exponent

SHRINK_WEIGHT = 0.25  # weight of the open tags' mean e-fold region shrink, against 1 per tag localized
DRAWS = 3  # imagined scenes (tags drawn in their regions, with their own reader draws) per step
MAX_SPREAD_M = 0.5  # [m] a region wider than this along an axis is drawn over this width
MODEL_WEIGHT = 0.6  # a tag no point of the scan sees with more of the pattern than this is not modelled
MODEL_BUDGET = 240  # tags localized in the models per step (about 55 ms each, realistic): fewer draws past it
NEAR_TAGS = 4  # open tags nearest the antenna that get their own short scans
OVERSHOOT_M = 0.4  # [m] how far past a tag the crossing scan goes


class LookaheadPlanner:
    """The candidate scan that localizes most per metre in the session's belief (``lookahead``)."""

    name = "lookahead"
    simulation_only = False  # it models the scene from estimates: a real session can attach it

    def __init__(self, draws: int = DRAWS) -> None:
        self.draws = draws
        self.last_draws = 0  # imagined scenes the last step used (fewer than ``draws`` past the budget)
        self._session: Any = None
        self._rng = np.random.default_rng(0)

    def attach(self, session: Any) -> None:
        """The session it plans for (its localizer is forked for every candidate and draw)."""
        self._session = session

    def reset(self, settings: Settings, *, rng: np.random.Generator) -> None:
        """Take the round's randomness for the imagined scenes and reader draws."""
        self._rng = rng

    def candidates(self, state: PlannerState) -> list[tuple[float, float]]:
        """The grid, then a scan to and a scan across each of the nearest open tags, all ≥ MIN_SCAN_M long."""
        track, here = state.settings.track, state.antenna
        points = list(setpoint_grid(track))
        located = [e for e in state.estimates if not e.converged and e.position is not None]
        located.sort(key=lambda e: (math.dist(here, e.position[:2]), e.epc))
        for e in located[:NEAR_TAGS]:
            over = np.array(e.position[:2])
            away = over - np.asarray(here)
            norm = float(np.linalg.norm(away))
            past = over + (away / norm if norm > 1e-9 else np.array([1.0, 0.0])) * OVERSHOOT_M
            for p in (over, past):
                points.append((float(np.clip(p[0], *track.x)), float(np.clip(p[1], *track.y))))
        unique = dict.fromkeys((round(x, 6), round(y, 6)) for x, y in points)
        return [c for c in unique if math.dist(here, c) >= MIN_SCAN_M]

    def imagined_scenes(self, located: list[TagEstimate], settings: Settings,
                        silent: tuple[TagEstimate, ...] = ()) -> list[Scene]:
        """``draws`` scenes, each tag drawn uniformly in its region (capped, inside the volume).

        ``silent`` tags (the localized ones) stand at their estimates, after the drawn ones.
        """
        region, box = settings.region, settings.convergence.box
        lo = np.array([region.x[0], region.y[0], region.z[0]])
        hi = np.array([region.x[1], region.y[1], region.z[1]])
        scenes = []
        for _ in range(self.draws):
            tags = []
            for e in located:
                spread = np.minimum(np.nan_to_num(np.asarray(e.box(box)), posinf=MAX_SPREAD_M),
                                    MAX_SPREAD_M)
                point = np.asarray(e.position) + self._rng.uniform(-0.5, 0.5, 3) * spread
                tags.append(SceneTag(e.epc, *np.clip(point, lo, hi).tolist()))
            tags.extend(SceneTag(e.epc, *e.position) for e in silent)
            scenes.append(Scene(tuple(tags)))
        return scenes

    def next_setpoint(self, state: PlannerState) -> tuple[float, float]:
        """The candidate with the best modelled gain per metre, averaged over the draws."""
        from rlsar.sim.scanner import SimScanner

        here = state.antenna
        candidates = self.candidates(state)
        located = [e for e in state.estimates if not e.converged and e.position is not None]
        if self._session is None or not located:  # nothing to model: cover the most new ground
            return max(candidates, key=lambda c: math.dist(here, c))
        done = tuple(e for e in state.estimates if e.converged and e.position is not None)
        heights = state.settings.track.antenna_z - np.array([e.position[2] for e in located])
        xy = np.array([e.position[:2] for e in located])
        q = pattern_exponent(state.settings.sim.beamwidth_deg)
        seen = [(np.maximum(heights, 1e-3) / np.hypot(heights, _distance_to_segment(xy, here, c)))
                ** q >= MODEL_WEIGHT for c in candidates]
        modelled = max(1, int(sum(s.sum() for s in seen)))
        draws = max(1, min(self.draws, MODEL_BUDGET // modelled))
        self.last_draws = draws
        # every step draws all ``self.draws`` scenes and seeds, so the budget never shifts the stream
        models = [SimScanner(scene, state.settings, rng=np.random.default_rng(0), start=here)
                  for scene in self.imagined_scenes(located, state.settings, done)[:draws]]
        seeds = [int(s) for s in self._rng.integers(2**63, size=self.draws)][:draws]
        silent = [e.epc for e in done]
        before = {e.epc: e for e in located}
        best, best_score = candidates[0], -math.inf
        for c, sees in zip(candidates, seen, strict=True):
            unseen = silent + [e.epc for e, s in zip(located, sees, strict=True) if not s]
            score = 0.0
            for model, seed in zip(models, seeds, strict=True):
                scanner = model.fork(np.random.default_rng(seed))
                scanner.stop_reporting(unseen)
                twin = self._session.fork(scanner, detached=True)
                twin.advance(c)
                gained = twin.converged - self._session.converged
                shrink = sum(_log_shrink(before[e.epc], e) for e in twin.estimates
                             if e.epc in before)
                score += gained + SHRINK_WEIGHT * shrink / len(located)
            score /= len(models) * math.dist(here, c)
            if score > best_score:
                best, best_score = c, score
        return best


def _distance_to_segment(points: np.ndarray, a: tuple[float, float], b: tuple[float, float]
                         ) -> np.ndarray:
    """Horizontal distance [m] of each point (N, 2) to the segment from ``a`` to ``b``."""
    a_, b_ = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    ab = b_ - a_
    t = np.clip((points - a_) @ ab / max(float(ab @ ab), 1e-12), 0.0, 1.0)
    return np.linalg.norm(points - (a_ + t[:, None] * ab), axis=1)


def _log_shrink(old: TagEstimate, new: TagEstimate) -> float:
    """ln(volume before / after) of a tag's region (eq. 3.13's box); 0 if it did not shrink or is unknown."""
    old_volume, new_volume = math.prod(old.region), math.prod(new.region)
    if not (math.isfinite(old_volume) and math.isfinite(new_volume)) or new_volume <= 0:
        return 0.0
    return max(0.0, math.log(old_volume / new_volume))
