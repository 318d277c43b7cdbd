"""Fit ``[sar] region_sigma`` on held-out simulated sessions (docs/pipeline.md, "Region").

    python benchmarks/calibrate_region.py CONFIG [EPISODES] [LEVEL] [PLANNERS] [TAGS] [BINS]

CONFIG is a configuration (``calibrated``, ``realistic`` or a file). For
every planner of PLANNERS (default ``random,spiral,greedy,ppo``) and every
tag count of TAGS (default ``5,15,30,50``), EPISODES sessions (default 5) fly
random scenes from a stream of their own (no evaluation or training scene)
with the configuration's own criteria, as a user's session would: the
estimates a planner stops on are the ones calibrated. For every located tag
after every scan, the score is the largest |error| over the unscaled box's
half-size (the voxel or lobe box of ``[sar] region_box``) along x, y, z;
``region_sigma`` is the score's LEVEL quantile (default 0.95) over z(LEVEL), the
normal quantile of :func:`rlsar.sar.confidence.region_scale`. With BINS > 1
the tag-steps are split into BINS bins of equal count by the coherence of the
tag's refined peak, and each bin gets its own σ (Mondrian split-conformal;
``[sar] region_coherence`` and ``region_sigmas``), made to fall as coherence
grows. The sessions depend on the σ they run with (a converged tag stops), so
run it again with the fitted values until they hold still; it prints the
coverage per planner and per step.
"""

from __future__ import annotations

import sys
from concurrent.futures import ProcessPoolExecutor
from statistics import NormalDist

import numpy as np

from rlsar.config import load_settings
from rlsar.experiments.episode import run_episode
from rlsar.sar.confidence import region_scale
from rlsar.session import StepEvent
from rlsar.sim.scene import random_scene

CALIBRATION_STREAM = 0xCA11B  # scenes apart from evaluation (0x5CE4E) and training draws


def _episode(args: tuple[str, str, int, int]) -> np.ndarray:
    """(step, score, converged, coherence) of every located tag after every scan of one session."""
    config, planner, n_tags, index = args
    scene = random_scene(n_tags, rng=np.random.default_rng([CALIBRATION_STREAM, n_tags, index]))
    settings = load_settings(config)
    truth = {t.epc: np.array([t.x, t.y, t.z]) for t in scene.tags}
    rows: list[tuple[float, float, float, float]] = []

    def on_event(event: StepEvent) -> None:
        for e in event.estimates:
            if e.position is None:
                continue
            scale = region_scale(settings.sar, e.coherence)
            half_box = np.asarray(e.region) / (2.0 * scale)  # the unscaled box
            score = float(np.max(np.abs(np.subtract(e.position, truth[e.epc])) / half_box))
            rows.append((event.step, score, float(e.converged), e.coherence))

    run_episode(scene, settings, planner, CALIBRATION_STREAM + 1000 * n_tags + index,
                listeners=[on_event], keep_events=False)
    return np.array(rows).reshape(-1, 4)


def _z(level: float) -> float:
    return NormalDist().inv_cdf((1.0 + level ** (1.0 / 3.0)) / 2.0)


def main() -> None:
    config = sys.argv[1] if len(sys.argv) > 1 else "calibrated"
    episodes = int(sys.argv[2]) if len(sys.argv) > 2 else 5
    level = float(sys.argv[3]) if len(sys.argv) > 3 else 0.95
    planners = (sys.argv[4] if len(sys.argv) > 4 else "random,spiral,greedy,ppo").split(",")
    tags = [int(n) for n in (sys.argv[5] if len(sys.argv) > 5 else "5,15,30,50").split(",")]
    jobs = [(config, p, n, i) for p in planners for n in tags for i in range(episodes)]
    with ProcessPoolExecutor(2) as pool:
        runs = list(pool.map(_episode, jobs))
    data = np.concatenate(runs)
    step, score, coherence = data[:, 0], data[:, 1], data[:, 3]
    bins = int(sys.argv[6]) if len(sys.argv) > 6 else 1
    edges = np.quantile(coherence, np.arange(1, bins) / bins) if bins > 1 else np.zeros(0)
    which = np.searchsorted(edges, coherence, side="right")
    sigmas = np.array([np.quantile(score[which == b], level) / _z(level) for b in range(bins)])
    sigmas = np.maximum.accumulate(sigmas[::-1])[::-1]  # never tighter for a less coherent peak
    allowed = sigmas[which] * _z(level)  # each tag-step's score bound
    configured = load_settings(config).sar
    print(f"{config}: {len(jobs)} sessions ({', '.join(planners)}; {tags} tags), "
          f"{len(score)} located tag-steps")
    if bins > 1:
        print(f"region_coherence = [{', '.join(f'{e:.3f}' for e in edges)}]")
        print(f"region_sigmas = [{', '.join(f'{v:.3f}' for v in sigmas)}]   (level {level}; "
              f"configured {list(configured.region_sigmas) or configured.region_sigma})")
    else:
        print(f"region_sigma = {sigmas[0]:.3f}   (level {level}: score quantile "
              f"{sigmas[0] * _z(level):.3f}; configured {configured.region_sigma})")
    threshold = allowed
    for p in planners:
        mine = np.array([job[1] == p for job, r in zip(jobs, runs, strict=True)
                         for _ in range(len(r))], dtype=bool)
        held = score <= threshold
        done = mine & (data[:, 2] > 0)
        print(f"  {p:8s} holds the tag: every step {np.mean(held[mine]):.3f}, "
              f"while converged {np.mean(held[done]) if done.any() else float('nan'):.3f}")
    per_step = [float(np.mean((score <= threshold)[step == k])) for k in np.unique(step)]
    print("coverage per step:", " ".join(f"{c:.2f}" for c in per_step))
    print("nominal -> measured:", ", ".join(
        f"{p:.2f} -> {np.mean(score <= sigmas[which] * _z(p)):.3f}"
        for p in (0.5, 0.7, 0.8, 0.9, 0.95, 0.99)))


if __name__ == "__main__":
    main()
