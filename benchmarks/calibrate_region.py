"""Fit ``[sar] region_sigma`` on held-out simulated scenes (docs/pipeline.md, "Region").

    python benchmarks/calibrate_region.py CONFIG [episodes] [level]

CONFIG is a configuration (``calibrated``, ``realistic`` or a file). Each
episode is a random 15-tag scene from a stream of its own (no evaluation or
training scene), flown by the random planner for 20 steps with eq. 3.13 made
unreachable, so that every step of every session is seen. For every located
tag at every step, the score is the largest |error| over the interval's
voxel-box half-size along the three axes; ``region_sigma`` is the score's
``level`` quantile over z(level), the normal quantile of the model in
:func:`rlsar.sar.confidence.region_scale`. Prints the fit, the coverage at
each step and the nominal-against-measured curve.
"""

from __future__ import annotations

import sys
from concurrent.futures import ProcessPoolExecutor
from statistics import NormalDist

import numpy as np

from rlsar.config import load_settings
from rlsar.planning.registry import make_planner
from rlsar.sar.confidence import region_scale
from rlsar.session import Session, StepEvent
from rlsar.sim.scanner import SimScanner
from rlsar.sim.scene import random_scene, settings_for_scene

CALIBRATION_STREAM = 0xCA11B  # scenes apart from evaluation (0x5CE4E) and training draws
STEPS = 20


def _episode(args: tuple[str, int]) -> np.ndarray:
    """(step, score, los) of every located tag after every scan of one session."""
    config, index = args
    scene = random_scene(15, rng=np.random.default_rng([CALIBRATION_STREAM, index]))
    settings = settings_for_scene(load_settings(config), scene).replace("convergence", dop=1e-12)
    scale = region_scale(settings.sar)
    truth = {t.epc: (np.array([t.x, t.y, t.z]), t.los) for t in scene.tags}
    rows: list[tuple[float, float, float]] = []

    def on_event(event: StepEvent) -> None:
        for e in event.estimates:
            if e.position is None:
                continue
            where, los = truth[e.epc]
            half_box = np.asarray(e.region) / (2.0 * scale)  # the unscaled voxel box
            score = float(np.max(np.abs(np.subtract(e.position, where)) / half_box))
            rows.append((event.step, score, float(los)))

    scanner = SimScanner(scene, settings, rng=np.random.default_rng([CALIBRATION_STREAM, index, 1]))
    session = Session(scanner, settings, targets=scene.epcs, max_steps=STEPS, listeners=[on_event],
                      keep_events=False)
    session.run(make_planner("random"), rng=np.random.default_rng([CALIBRATION_STREAM, index, 2]))
    return np.array(rows)


def _z(level: float) -> float:
    return NormalDist().inv_cdf((1.0 + level ** (1.0 / 3.0)) / 2.0)


def main() -> None:
    config = sys.argv[1] if len(sys.argv) > 1 else "calibrated"
    episodes = int(sys.argv[2]) if len(sys.argv) > 2 else 20
    level = float(sys.argv[3]) if len(sys.argv) > 3 else 0.95
    with ProcessPoolExecutor(2) as pool:
        data = np.concatenate(list(pool.map(_episode, [(config, i) for i in range(episodes)])))
    step, score, los = data[:, 0], data[:, 1], data[:, 2].astype(bool)
    threshold = float(np.quantile(score, level))
    sigma = threshold / _z(level)
    print(f"{config}: {episodes} episodes, {len(score)} located tag-steps")
    print(f"region_sigma = {sigma:.3f}   (level {level}: score quantile {threshold:.3f})")
    per_step = [float(np.mean(score[step == k] <= threshold)) for k in range(STEPS + 1)]
    print("coverage per step:", " ".join(f"{c:.2f}" for c in per_step))
    print(f"lowest {min(per_step):.3f} at step {int(np.argmin(per_step))}; line of sight "
          f"{np.mean(score[los] <= threshold):.3f}, hidden {np.mean(score[~los] <= threshold):.3f}")
    print("nominal -> measured:", ", ".join(
        f"{p:.2f} -> {np.mean(score <= sigma * _z(p)):.3f}" for p in (0.5, 0.7, 0.8, 0.9, 0.95, 0.99)))
    print(f"the voxel box itself (scale 1) holds {np.mean(score <= 1.0):.3f}")


if __name__ == "__main__":
    main()
