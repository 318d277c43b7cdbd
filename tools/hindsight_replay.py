"""Is the hindsight bound's plan good in itself, or only for the reader draws it searched with?

    python tools/hindsight_replay.py ROUND [ROUND ...]

For each realistic random evaluation round (the scenes of ``rlsar evaluate
--scene random --config realistic --seed 0``), the hindsight planner searches
its setpoints with the round's own reader randomness; the same setpoints are
then flown, open loop, on the same scene with six other reader seeds. If the
plan's tag count holds, the bound's lead over the other planners is planning,
not foreknowledge of the noise. Prints one JSON line per round.
"""

from __future__ import annotations

import json
import sys

import numpy as np

from rlsar.config import load_settings
from rlsar.experiments.episode import run_episode
from rlsar.planner import PlannerState
from rlsar.session import Session
from rlsar.sim.scanner import SimScanner
from rlsar.sim.scene import evaluation_scenes, settings_for_scene

OTHER_SEEDS = range(100, 106)


class Replay:
    """Flies a fixed list of setpoints (the last one again if the session asks for more)."""

    name = "replay"

    def __init__(self, points: list[tuple[float, float]]) -> None:
        self.points = points
        self.i = 0

    def reset(self, settings: object, *, rng: np.random.Generator) -> None:
        self.i = 0

    def next_setpoint(self, state: PlannerState) -> tuple[float, float]:
        point = self.points[min(self.i, len(self.points) - 1)]
        self.i += 1
        return point


def main() -> None:
    settings = load_settings("realistic")
    scenes = evaluation_scenes(10, 0)
    for r in (int(a) for a in sys.argv[1:]):
        scene = scenes[r]
        episode = run_episode(scene, settings, "hindsight", r)
        plan = [event.path[-1] for event in episode.result.events[1:]]
        own = sum(e.converged for e in episode.result.estimates)
        scene_settings = settings_for_scene(settings, scene)
        others = []
        for seed in OTHER_SEEDS:
            reader_seed, planner_seed = np.random.SeedSequence(seed).spawn(2)
            scanner = SimScanner(scene, scene_settings, rng=np.random.default_rng(reader_seed))
            session = Session(scanner, scene_settings, targets=scene.epcs)
            result = session.run(Replay(plan), rng=np.random.default_rng(planner_seed))
            others.append((sum(e.converged for e in result.estimates), round(result.distance_m, 2)))
        print(json.dumps({"round": r, "own": [own, round(episode.result.distance_m, 2)],
                          "other_seeds": others, "plan": plan}), flush=True)


if __name__ == "__main__":
    main()
