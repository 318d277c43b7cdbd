"""The cost of the realistic refinement: 20-step sessions, as it was against as it is now.

    python benchmarks/bench_candidates.py [SESSIONS]

Flies spiral on SESSIONS held-out scenes (default 3) with eq. 3.13 made
unreachable, so every setting flies the same 20 steps: the packaged
``realistic`` configuration (four candidates on fine grids of factor 8), the same
with factor 5, and as it was before (one candidate, factor 5, the voxel box,
one σ), back to back, and prints the ratios to the last.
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
    factor5 = now.replace("sar", refine_factor=5)
    before = factor5.replace("sar", refine_candidates=1, region_box="voxels", region_coherence=(),
                             region_sigmas=(), region_level=0.97, region_sigma=0.539)
    scenes = evaluation_scenes(sessions, 60_000)
    run_episode(scenes[0], now, "spiral", 0, max_steps=1, keep_events=False)  # compile
    seconds = {}
    for name, settings in (("before: one candidate, factor 5", before),
                           ("four candidates, factor 5", factor5),
                           ("four candidates, factor 8 (realistic)", now)):
        start = time.perf_counter()
        for i, scene in enumerate(scenes):
            run_episode(scene, settings, "spiral", i, keep_events=False)
        seconds[name] = (time.perf_counter() - start) / sessions
        print(f"{name}: {seconds[name]:.2f} s per 20-step session")
    first = seconds["before: one candidate, factor 5"]
    for name, value in seconds.items():
        print(f"{name}: {value / first:.2f} x before")


if __name__ == "__main__":
    main()
