"""Environment steps per second of rlsar/Scan-v0 (random actions, 15-tag random scenes).

    python benchmarks/bench_env.py [steps] [scene_pool] [config] [worlds]

With a fourth argument ``worlds`` the episodes draw their world from the
configuration's ``[train]`` ranges, as ``rlsar train`` does.

The number that decides whether 150,000-step PPO training fits on this machine.
"""

from __future__ import annotations

import sys
import time

import numpy as np

from rlsar.config import load_settings
from rlsar.planning.env import ScanEnv
from rlsar.planning.worlds import TrainingWorlds


def main() -> None:
    steps = int(sys.argv[1]) if len(sys.argv) > 1 else 60
    pool = int(sys.argv[2]) if len(sys.argv) > 2 else 0
    config = sys.argv[3] if len(sys.argv) > 3 else "calibrated"
    settings = load_settings(config)
    worlds = TrainingWorlds(settings) if sys.argv[4:5] == ["worlds"] else None
    env = ScanEnv(n_tags=15, max_steps=20, scene_pool=pool, settings=settings, worlds=worlds)
    rng = np.random.default_rng(0)
    env.reset(seed=0)
    resets, t = 1, time.perf_counter()
    for _ in range(steps):
        _, _, term, trunc, _ = env.step(rng.uniform(-1, 1, 2).astype(np.float32))
        if term or trunc:
            env.reset()
            resets += 1
    dt = time.perf_counter() - t
    rate = steps / dt
    label = f"{config}{' worlds' if worlds else ''}"
    print(f"{label}, scene pool {pool}: {steps} steps and {resets} resets in {dt:.1f} s: "
          f"{rate:.2f} steps/s; 150,000 steps would take {150_000 / rate / 3600:.1f} h in one process")


if __name__ == "__main__":
    main()
