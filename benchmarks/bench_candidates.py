"""The cost of refining several candidates: realistic 20-step sessions, one candidate against four.

    python benchmarks/bench_candidates.py [SESSIONS]

Flies spiral on SESSIONS held-out scenes (default 3) with eq. 3.13 made
unreachable, so both settings fly the same 20 steps, once with the packaged
``realistic`` configuration and once with it as it was before the candidates
(one candidate, the voxel box, one σ), back to back, and prints the ratio.
"""

from __future__ import annotations

import sys
import time

from rlsar.config import load_settings
from rlsar.experiments.episode import run_episode
from rlsar.sim.scene import evaluation_scenes


def main() -> None:
    sessions = int(sys.argv[1]) if len(sys.argv) > 1 else 3
    now = load_settings("realistic").replace("convergence", dop=1e-12)
    before = now.replace("sar", refine_candidates=1, region_box="voxels", region_coherence=(),
                         region_sigmas=(), region_level=0.97, region_sigma=0.539)
    scenes = evaluation_scenes(sessions, 60_000)
    run_episode(scenes[0], now, "spiral", 0, max_steps=1, keep_events=False)  # compile
    seconds = {}
    for name, settings in (("one candidate (before)", before), ("four candidates", now)):
        start = time.perf_counter()
        for i, scene in enumerate(scenes):
            run_episode(scene, settings, "spiral", i, keep_events=False)
        seconds[name] = (time.perf_counter() - start) / sessions
        print(f"{name}: {seconds[name]:.2f} s per 20-step session")
    print(f"ratio {seconds['four candidates'] / seconds['one candidate (before)']:.2f}")


if __name__ == "__main__":
    main()
