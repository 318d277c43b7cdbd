"""The hindsight planner: the yardstick of evaluation, not a planner for a real track.

It knows the scene and replays the round's reader randomness: every future
it considers is the session itself, copied with its simulated reader's random
state, scanned to a candidate setpoint. From the state after τ_init it
searches the setpoint sequence that localizes every target (eq. 3.13) with the
least travel: a beam search over a grid of setpoints that covers the track's
border and interior, bounded from above by replays of the other planners on
the same round (the same reader draws and planner seed), so it never flies
further than the best of them. Each planner's distance divided by this one's
says how far it is from the best it could have done. Refused outside the
simulator.

The *distance bound* (``--planner hindsight-distance``) bounds the other
way: it takes the tag count K the hindsight bound reached and searches for the
shortest flight that localizes at least K tags, its candidates the setpoint
grid and the point above each of the 16 tags still open nearest the antenna
(the oracle knows where they are; a 15-tag store offers every one), its beam
ranked by distance flown plus the open tags still owed at the distance per
tag of the best plan so far. It starts from the hindsight
bound's own plan, so it never flies further at K tags.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from rlsar.config import Settings
from rlsar.errors import RlsarError
from rlsar.paths import setpoint_grid
from rlsar.planner import PlannerState

BEAM_WIDTH = 2  # partial sequences kept after each step
DISTANCE_BEAM_WIDTH = 3  # partial sequences the distance bound keeps after each step
DISTANCE_TAG_CANDIDATES = 16  # the open tags nearest the antenna whose points it considers
RIVALS = ("greedy", "spiral", "random", "ppo")  # replayed on the same round, to bound the search


@dataclass
class _Plan:
    setpoints: list[tuple[float, float]] = field(default_factory=list)
    distance_m: float = math.inf
    converged: int = -1
    complete: bool = False
    source: str = "search"

    def better_than(self, other: _Plan) -> bool:
        if self.complete != other.complete:
            return self.complete
        if self.converged != other.converged:
            return self.converged > other.converged
        return self.distance_m < other.distance_m


def _fork(session: Any) -> Any:
    """A copy of the session, reader randomness included, that tells no listener and keeps no log."""
    return session.fork(session.scanner.fork())


class HindsightPlanner:
    """The hindsight bound (``--planner hindsight``, evaluation only)."""

    name = "hindsight"

    def __init__(self, make_planner: Callable[[str], Any], *, objective: str = "tags") -> None:
        self._make_planner = make_planner  # the registry's, for the rivals (it imports this module)
        self.objective = objective  # "tags": most tags, then least travel; "distance": see above
        if objective == "distance":
            self.name = "hindsight-distance"
        self._session: Any = None
        self._plan: list[tuple[float, float]] | None = None
        self._rng: np.random.Generator | None = None
        self.source = ""  # which search or rival gave the plan flown

    def attach(self, session: Any) -> None:
        """The simulated session to search from (given by the simulator's episode runner)."""
        from rlsar.sim.scanner import SimScanner

        if not isinstance(session.scanner, SimScanner):
            raise RlsarError("the hindsight planner knows the scene and the reader's randomness: "
                             "it runs in the simulator only (rlsar simulate, rlsar evaluate)")
        self._session = session

    def reset(self, settings: Settings, *, rng: np.random.Generator) -> None:
        """Keep a copy of the round's planner randomness for the rivals' replays."""
        self._rng = copy.deepcopy(rng)
        self._plan = None

    def next_setpoint(self, state: PlannerState) -> tuple[float, float]:
        """The next setpoint of the best sequence found from the state after τ_init."""
        if self._session is None:
            raise RlsarError("the hindsight planner runs in the simulator only (rlsar simulate, "
                             "rlsar evaluate): it needs the simulated session")
        if self._plan is None:
            best = self._search()
            if self.objective == "distance":
                best = self._shortest(best)
            self._plan, self.source = list(best.setpoints), best.source
        if not self._plan:  # the search ran out of steps: stay where we are
            return state.antenna
        return self._plan.pop(0)

    def _search(self) -> _Plan:
        root = _fork(self._session)
        best = _Plan()
        for plan in self._rivals(root):
            if plan.better_than(best):
                best = plan
        candidates = setpoint_grid(root.settings.track)
        beam: list[tuple[Any, list[tuple[float, float]]]] = [(root, [])]
        while beam:
            kept: list[tuple[tuple[int, float], Any, _Plan]] = []  # the next beam, built as it goes
            for session, seq in beam:
                here = session.scanner.position
                for c in candidates:
                    step = math.dist(here, c)
                    if step < 1e-6 or (best.complete and session.distance_m + step >= best.distance_m):
                        continue  # nowhere to go, or it cannot beat the best complete sequence
                    child = _fork(session)
                    child.advance(c)
                    plan = _Plan(seq + [c], child.distance_m, sum(e.converged for e in child.estimates),
                                 child.all_converged)
                    if plan.better_than(best):
                        best = plan
                    if child.done:
                        continue
                    key = (-plan.converged, plan.distance_m)
                    place = (round(c[0], 3), round(c[1], 3), plan.converged)
                    twin = [i for i, (_, _, p) in enumerate(kept) if (round(p.setpoints[-1][0], 3),
                            round(p.setpoints[-1][1], 3), p.converged) == place]
                    if twin and kept[twin[0]][0] <= key:
                        continue  # the same place with the same tags done, no shorter: one is enough
                    if twin:
                        del kept[twin[0]]
                    kept.append((key, child, plan))
                    kept.sort(key=lambda item: item[0])
                    del kept[BEAM_WIDTH:]  # a session copy is tens of MB: keep only the beam alive
            beam = [(child, plan.setpoints) for _, child, plan in kept]
        return best

    def _shortest(self, bound: _Plan) -> _Plan:
        """The shortest flight found that localizes at least as many tags as ``bound``."""
        root = _fork(self._session)
        goal = bound.converged
        best = bound
        start = sum(e.converged for e in root.estimates)
        if goal <= start:
            return best
        grid = setpoint_grid(root.settings.track)
        truth = {t.epc: (t.x, t.y) for t in root.scanner.scene.tags}
        (x0, x1), (y0, y1) = root.settings.track.x, root.settings.track.y
        beam: list[tuple[Any, list[tuple[float, float]]]] = [(root, [])]
        while beam:
            per_tag = best.distance_m / max(1, goal - start)  # what a tag costs the best plan
            kept: list[tuple[float, Any, _Plan]] = []
            for session, seq in beam:
                here = session.scanner.position
                open_tags = [truth[e.epc] for e in session.estimates
                             if not e.converged and e.epc in truth]
                if len(open_tags) > DISTANCE_TAG_CANDIDATES:  # the nearest, in the tags' order
                    near = sorted(range(len(open_tags)), key=lambda i: math.dist(here, open_tags[i]))
                    open_tags = [open_tags[i] for i in sorted(near[:DISTANCE_TAG_CANDIDATES])]
                above = [(min(max(x, x0), x1), min(max(y, y0), y1)) for x, y in open_tags]
                for c in grid + above:
                    step = math.dist(here, c)
                    if step < 1e-6 or session.distance_m + step >= best.distance_m:
                        continue  # nowhere to go, or no shorter than the best found
                    child = _fork(session)
                    child.advance(c)
                    done = sum(e.converged for e in child.estimates)
                    plan = _Plan(seq + [c], child.distance_m, done, child.all_converged,
                                 "distance search")
                    if done >= goal:
                        best = plan  # shorter, by the pruning above
                        continue
                    if child.done:
                        continue
                    score = plan.distance_m + (goal - done) * per_tag
                    kept.append((score, child, plan))
                    kept.sort(key=lambda item: item[0])
                    del kept[DISTANCE_BEAM_WIDTH:]  # session copies are large: keep the beam only
            beam = [(child, plan.setpoints) for _, child, plan in kept]
        return best

    def _rivals(self, root: Any) -> list[_Plan]:
        """Each rival planner flown from the same state with the same randomness."""
        plans = []
        for name in RIVALS:
            try:
                planner = self._make_planner(name)
            except (RlsarError, ImportError):
                continue  # e.g. the PPO policy needs the rl extra
            session = _fork(root)
            planner.reset(session.settings, rng=copy.deepcopy(self._rng))
            seq = []
            while not session.done:
                setpoint = planner.next_setpoint(session.state())
                seq.append(setpoint)
                session.advance(setpoint)
            plans.append(_Plan(seq, session.distance_m, sum(e.converged for e in session.estimates),
                               session.all_converged, f"rival {name}"))
        return plans
