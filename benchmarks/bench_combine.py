"""Accuracy of the two combine modes on fixed-frequency and on hopping data.

    python benchmarks/bench_combine.py

Thesis store, tau_init then one serpentine pass, 5 seeds; 3D error of the
line-of-sight and hidden tags, with `combine = "clusters"` (thesis) and
`combine = "channels"`, for the thesis preset (915 MHz) and the realistic one
(50-channel FCC hopping and multipath).
"""

from __future__ import annotations

import numpy as np

from rlsar.config import Settings
from rlsar.paths import tau_init
from rlsar.records import Move
from rlsar.sar.localizer import Localizer
from rlsar.sim.scanner import SimScanner
from rlsar.sim.scene import store_scene

SERPENTINE = [Move(x, y) for x, y in [(0.1, 0.1), (2.9, 0.1), (2.9, 0.7), (0.1, 0.7), (0.1, 1.3),
                                     (2.9, 1.3), (2.9, 1.9), (0.1, 1.9)]]


def main() -> None:
    scene = store_scene()
    print("| data | combine | LoS mean [m] | LoS p90 [m] | hidden mean [m] | hidden p90 [m] |")
    print("|---|---|---|---|---|---|")
    for preset in ("thesis", "realistic"):
        real = preset == "realistic"
        for combine in ("clusters", "channels"):
            s = Settings().replace("sim", preset=preset, hopping=real, multipath=real)
            s = s.replace("sar", combine=combine)
            los, hidden = [], []
            for seed in range(5):
                sim = SimScanner(scene, s, rng=np.random.default_rng(seed))
                loc = Localizer(sim.settings, scene.epcs)
                loc.update(sim.scan(tau_init(s.track)))
                est = {e.epc: e for e in loc.update(sim.scan(SERPENTINE))}
                for t in scene.tags:
                    pos = est[t.epc].position
                    err = np.inf if pos is None else np.linalg.norm(np.subtract(pos, (t.x, t.y, t.z)))
                    (los if t.los else hidden).append(err)
            los, hidden = np.array(los), np.array(hidden)
            print(f"| {preset} | {combine} | {los.mean():.3f} | {np.percentile(los, 90):.3f} "
                  f"| {hidden.mean():.3f} | {np.percentile(hidden, 90):.3f} |")


if __name__ == "__main__":
    main()
