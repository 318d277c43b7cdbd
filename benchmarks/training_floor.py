"""The hologram work a training step needs, and the floor it puts under 150,000 interactions.

    NUMBA_NUM_THREADS=1 python benchmarks/training_floor.py [steps] [config] [policy.zip]

Flies a policy (default: the shipped one) in training episodes drawn from the
configuration's ``[train]`` worlds, as ``rlsar train`` does (scene pool 8), and
counts, per simulator preset, the eq. 3.8 terms the localizer evaluates (rows
after binning × points, on the voxel grid and the refinement grid) and the
time per step and in the kernel (on one thread, as a training worker runs it).
The floor is that kernel time alone for 150,000 interactions drawn in the
same proportions, spread over every core of this machine with no other cost:
no training run can be faster than it without evaluating fewer terms or a
faster kernel. For comparison the kernel's rate on synthetic groups of 7 rows
(a hopping reader's) is printed too.
"""

from __future__ import annotations

import json
import os
import sys
import time
from collections import defaultdict
from pathlib import Path

import numpy as np

from rlsar.config import load_settings
from rlsar.planning.env import ScanEnv
from rlsar.planning.ppo import SHIPPED_POLICY, _load_model
from rlsar.planning.worlds import TrainingWorlds
from rlsar.sar import hologram
from rlsar.sar.groups import CoherentGroups

INTERACTIONS = 150_000


def kernel_rate(points: np.ndarray, rows: int = 20_000, repeat: int = 3) -> float:
    """Terms per second of the compiled kernel on ``points``: groups of 7 rows, as a hopping reader's."""
    rng = np.random.default_rng(0)
    pos = np.column_stack([rng.uniform(0, 3, rows), rng.uniform(0, 2, rows), np.full(rows, 2.4)])
    offsets = np.arange(0, rows + 1, 7, dtype=np.int64)
    offsets[-1] = rows
    groups = CoherentGroups(pos, rng.uniform(0, np.pi, rows), np.full(rows, 4 * np.pi / 0.3276),
                            offsets)
    hologram.holograms_fast(points, groups)  # compiled
    best = np.inf
    for _ in range(repeat):
        t = time.perf_counter()
        hologram.holograms_fast(points, groups)
        best = min(best, time.perf_counter() - t)
    return rows * points.shape[0] / best


def main() -> None:
    steps = int(sys.argv[1]) if len(sys.argv) > 1 else 200
    config = sys.argv[2] if len(sys.argv) > 2 else "configs/across_worlds_shaped.toml"
    policy = sys.argv[3] if len(sys.argv) > 3 else str(SHIPPED_POLICY)
    settings = load_settings(config)
    meta = json.loads(Path(policy).with_suffix(".json").read_text())
    env = ScanEnv(max_steps=20, scene_pool=8, settings=settings, worlds=TrainingWorlds(settings),
                  action=meta.get("action", "setpoint"))
    model = _load_model(policy, 0)
    terms: dict[str, float] = defaultdict(float)
    kernel_s: dict[str, float] = defaultdict(float)
    step_s: dict[str, float] = defaultdict(float)
    count: dict[str, int] = defaultdict(int)
    fine_s: dict[str, float] = defaultdict(float)
    preset = [""]
    fast = hologram.KERNELS["fast"]

    def counted(points: np.ndarray, groups: CoherentGroups) -> np.ndarray:
        t = time.perf_counter()
        out = fast(points, groups)
        dt = time.perf_counter() - t
        kernel_s[preset[0]] += dt
        terms[preset[0]] += groups.n_reads * points.shape[0]
        if points.shape[0] != voxels:  # the sub-voxel refinement's grid
            fine_s[preset[0]] += dt
        return out

    obs, _ = env.reset(seed=0)  # fills the pool: not counted
    assert env.session is not None
    voxels = env.session.localizer.points.shape[0]
    hologram.KERNELS["fast"] = counted
    env.session.localizer._kernel = counted
    for _ in range(steps):
        assert env.session is not None
        preset[0] = env.session.settings.sim.preset
        action, _ = model.predict(obs, deterministic=False)
        t = time.perf_counter()
        obs, _, term, trunc, _ = env.step(action)
        step_s[preset[0]] += time.perf_counter() - t
        count[preset[0]] += 1
        if term or trunc:
            obs, _ = env.reset()
            env.session.localizer._kernel = counted
    rate = kernel_rate(env.session.localizer.points)
    cores = os.cpu_count() or 1
    print(f"{steps} steps of {policy} in {config}'s worlds; the kernel on synthetic groups: "
          f"{rate:.3g} terms/s")
    floor = 0.0
    for name in sorted(count):
        n = count[name]
        share = n / steps
        floor += INTERACTIONS * share * kernel_s[name] / n / cores
        print(f"  {name}: {n} steps ({share:.0%}), {terms[name] / n:.3g} terms/step, "
              f"{step_s[name] / n * 1000:.0f} ms/step, {kernel_s[name] / n * 1000:.0f} ms of it "
              f"in the kernel at {terms[name] / kernel_s[name]:.3g} terms/s "
              f"({fine_s[name] / n * 1000:.0f} ms on the refinement grid)")
    print(f"kernel floor for {INTERACTIONS:,} interactions on {cores} cores: {floor / 60:.1f} min")


if __name__ == "__main__":
    main()
