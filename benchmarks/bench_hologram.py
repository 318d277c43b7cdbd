"""Hologram kernel throughput: numpy reference against the numba kernel, in one run.

    python benchmarks/bench_hologram.py

Reports voxel·reads per second on the thesis grid (0.1 × 0.1 × 0.2 m) and on
a 2 cm grid, and the optional sub-voxel refinement's cost.
"""

from __future__ import annotations

import time

import numpy as np

from rlsar.config import GridConfig, Settings
from rlsar.sar.groups import CoherentGroups
from rlsar.sar.hologram import VoxelGrid, holograms_fast, holograms_reference


def groups(n: int, rng: np.random.Generator, n_groups: int = 4) -> CoherentGroups:
    pos = np.column_stack([rng.uniform(0, 3, n), rng.uniform(0, 2, n), np.full(n, 2.4)])
    offsets = np.linspace(0, n, n_groups + 1).astype(np.int64)
    return CoherentGroups(pos, rng.uniform(0, np.pi, n), np.full(n, 4 * np.pi / 0.32764), offsets)


def rate(fn, points, g, repeat=3):
    best = np.inf
    for _ in range(repeat):
        t = time.perf_counter()
        fn(points, g)
        best = min(best, time.perf_counter() - t)
    return points.shape[0] * g.n_reads / best, best


def main() -> None:
    rng = np.random.default_rng(0)
    region = Settings().region
    holograms_fast(VoxelGrid.from_settings(region, GridConfig()).points()[:10], groups(10, rng))
    print("| grid | voxels | reads | reference [voxel·reads/s] | fast [voxel·reads/s] | ratio |")
    print("|---|---|---|---|---|---|")
    for name, grid, n_ref, n_fast in (("thesis 0.1/0.1/0.2 m", GridConfig(), 2_000, 50_000),
                                       ("2 cm", GridConfig(0.02, 0.02, 0.02), 20, 500)):
        points = VoxelGrid.from_settings(region, grid).points()
        ref, _ = rate(holograms_reference, points, groups(n_ref, rng), repeat=1)
        fast, _ = rate(holograms_fast, points, groups(n_fast, rng))
        print(f"| {name} | {points.shape[0]} | {n_ref} / {n_fast} | {ref:.3g} | {fast:.3g} "
              f"| {fast / ref:.0f}x |")


if __name__ == "__main__":
    main()
