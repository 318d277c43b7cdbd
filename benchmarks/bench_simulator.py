"""Time to simulate tau_init (6 m) for the 15-tag store scene, per preset.

    python benchmarks/bench_simulator.py
"""

from __future__ import annotations

import time

import numpy as np

from rlsar.config import Settings
from rlsar.paths import tau_init
from rlsar.sim.scanner import SimScanner
from rlsar.sim.scene import store_scene


def main() -> None:
    print("| preset | reads per tau_init | median time [ms] |")
    print("|---|---|---|")
    for preset in ("thesis", "realistic"):
        real = preset == "realistic"
        s = Settings().replace("sim", preset=preset, hopping=real, multipath=real)
        sim = SimScanner(store_scene(), s, rng=np.random.default_rng(0))
        traj = tau_init(s.track)
        times, n = [], 0
        for _ in range(20):
            t = time.perf_counter()
            log = sim.scan(traj)
            times.append(time.perf_counter() - t)
            n = len(log.reads)
        print(f"| {preset} | {n} | {1000 * np.median(times):.1f} |")


if __name__ == "__main__":
    main()
