"""Which of eq. 3.13's bounds keep tags open at the end of a round.

    python tools/open_tags.py CONFIG PLANNER [ROUNDS] [SEED]

Flies PLANNER on ROUNDS random held-out scenes (the evaluation stream from
SEED, default 50000) and, for every tag still open when the round ends,
counts which bounds of the box that decides convergence (c_x, c_y, c_z) and
of the DoP it exceeds.
"""

from __future__ import annotations

import sys
from collections import Counter

from rlsar.config import load_settings
from rlsar.experiments.episode import run_episode
from rlsar.sar.confidence import BOUND_NAMES, exceeded_bounds
from rlsar.sim.scene import evaluation_scenes


def main() -> None:
    settings = load_settings(sys.argv[1])
    planner = sys.argv[2]
    rounds = int(sys.argv[3]) if len(sys.argv) > 3 else 6
    seed = int(sys.argv[4]) if len(sys.argv) > 4 else 50_000
    c = settings.convergence
    failed: Counter[str] = Counter()
    combos: Counter[str] = Counter()
    total = 0
    for i, scene in enumerate(evaluation_scenes(rounds, seed)):
        episode = run_episode(scene, settings, planner, seed + i, keep_events=False)
        for e in episode.result.estimates:
            total += 1
            if e.converged:
                continue
            if e.position is None:
                combos["never located"] += 1
                continue
            names = exceeded_bounds(e.box(c.box), e.dop, c)
            failed.update(names)
            combos["+".join(names)] += 1
    still_open = sum(combos.values())
    print(f"{sys.argv[1]}, {planner}, {rounds} rounds: {still_open} of {total} tags open at the end "
          f"(box: {c.box}, bounds {c.cx}/{c.cy}/{c.cz} m, DoP {c.dop})")
    for name in BOUND_NAMES:
        print(f"  over the {name} bound: {failed[name]}")
    for combo, n in combos.most_common():
        print(f"  {combo}: {n}")


if __name__ == "__main__":
    main()
