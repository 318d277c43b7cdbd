"""Sub-voxel refinement of the peak: accuracy and cost against the plain argmax.

    python benchmarks/bench_refine.py

Thesis store, thesis preset, tau_init then one serpentine pass, 5 seeds.
"""

from __future__ import annotations

import time

import numpy as np
from bench_combine import SERPENTINE

from rlsar.config import Settings
from rlsar.paths import tau_init
from rlsar.sar.localizer import Localizer
from rlsar.sim.scanner import SimScanner
from rlsar.sim.scene import store_scene


def main() -> None:
    scene = store_scene()
    print("| refine | mean 3D error [m] | p90 [m] | localize time [s] (5 sessions) |")
    print("|---|---|---|---|")
    for refine in (False, True):
        s = Settings().replace("sar", refine=refine)
        errs, spent = [], 0.0
        for seed in range(5):
            sim = SimScanner(scene, s, rng=np.random.default_rng(seed))
            logs = [sim.scan(tau_init(s.track)), sim.scan(SERPENTINE)]
            t = time.perf_counter()
            loc = Localizer(sim.settings, scene.epcs)
            for log in logs:
                est = loc.update(log)
            spent += time.perf_counter() - t
            errs += [np.linalg.norm(np.subtract(e.position, (tg.x, tg.y, tg.z)))
                     for e, tg in zip(est, scene.tags, strict=True)]
        errs = np.array(errs)
        print(f"| {'on' if refine else 'off'} | {errs.mean():.3f} | {np.percentile(errs, 90):.3f} "
              f"| {spent:.2f} |")


if __name__ == "__main__":
    main()
