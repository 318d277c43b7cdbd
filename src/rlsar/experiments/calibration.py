"""Fitting the region's spread on held-out simulated sessions (``rlsar calibrate region``).

The packaged configurations' ``[sar] region_sigma`` (or ``region_coherence``
and ``region_sigmas``) come from here (docs/pipeline.md, "Region"). Sessions
fly random scenes from a stream of their own (no evaluation or training
scene) with the configuration's own criteria, as a user's session would, so
the estimates a planner stops on are the ones calibrated. For every located
tag after every scan the score is the largest |error| over the unscaled box's
half-size along x, y, z; σ is the score's ``level`` quantile over z(level),
the normal quantile of :func:`rlsar.sar.confidence.region_scale`. With
``bins`` > 1 the tag-steps are split into bins of equal count by the
coherence of the tag's refined peak, each bin with its own σ (Mondrian
split-conformal), made to fall as coherence grows. The sessions depend on the
σ they run with (a converged tag stops), so run it again with the fitted
values until they hold still.
"""

from __future__ import annotations

from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from statistics import NormalDist

import numpy as np

from rlsar.config import load_settings
from rlsar.experiments.episode import run_episode
from rlsar.session import StepEvent
from rlsar.sim.scene import random_scene
from rlsar.workers import single_threaded_children

CALIBRATION_STREAM = 0xCA11B  # scenes apart from evaluation (0x5CE4E) and training draws


@dataclass(frozen=True)
class RegionFit:
    """A fitted spread and how well it holds, per planner and per step."""

    config: str
    sessions: int
    level: float
    edges: tuple[float, ...]  # region_coherence (empty for one bin)
    sigmas: tuple[float, ...]  # region_sigmas, or (region_sigma,)
    tag_steps: int
    held_by_planner: dict[str, tuple[float, float]]  # every step, while converged
    held_per_step: tuple[float, ...]
    nominal_to_measured: tuple[tuple[float, float], ...]

    def lines(self, configured: str) -> list[str]:
        """The fit as a report, the config lines to paste first."""
        out = [f"{self.config}: {self.sessions} sessions, {self.tag_steps} located tag-steps"]
        if self.edges:
            out += [f"region_coherence = [{', '.join(f'{e:.3f}' for e in self.edges)}]",
                    f"region_sigmas = [{', '.join(f'{v:.3f}' for v in self.sigmas)}]   "
                    f"(level {self.level}; configured {configured})"]
        else:
            out.append(f"region_sigma = {self.sigmas[0]:.3f}   (level {self.level}; "
                       f"configured {configured})")
        out += [f"  {p:8s} holds the tag: every step {a:.3f}, while converged {c:.3f}"
                for p, (a, c) in self.held_by_planner.items()]
        out.append("coverage per step: " + " ".join(f"{c:.2f}" for c in self.held_per_step))
        out.append("nominal -> measured: " + ", ".join(f"{p:.2f} -> {m:.3f}"
                                                       for p, m in self.nominal_to_measured))
        return out


Room = tuple[float, float]  # the simulator's (floor_reflection, surface_reflection)


def _episode(args: tuple[str, str, int, int, Room | None]) -> np.ndarray:
    """(step, score, converged, coherence) of every located tag after every scan of one session."""
    config, planner, n_tags, index, room = args
    scene = random_scene(n_tags, rng=np.random.default_rng([CALIBRATION_STREAM, n_tags, index]))
    settings = load_settings(config)
    if room is not None:
        settings = settings.replace("sim", floor_reflection=room[0], surface_reflection=room[1])
    truth = {t.epc: np.array([t.x, t.y, t.z]) for t in scene.tags}
    rows: list[tuple[float, float, float, float]] = []

    def on_event(event: StepEvent) -> None:
        for e in event.estimates:
            if e.position is None:
                continue
            half_box = np.asarray(e.half_box)
            score = float(np.max(np.abs(np.subtract(e.position, truth[e.epc])) / half_box))
            rows.append((event.step, score, float(e.converged), e.coherence))

    run_episode(scene, settings, planner, CALIBRATION_STREAM + 1000 * n_tags + index,
                listeners=[on_event], keep_events=False)
    return np.array(rows).reshape(-1, 4)


def _z(level: float) -> float:
    return NormalDist().inv_cdf((1.0 + level ** (1.0 / 3.0)) / 2.0)


def fit_region(config: str, *, episodes: int = 5, level: float = 0.95,
               planners: tuple[str, ...] = ("random", "spiral", "greedy", "ppo"),
               tags: tuple[int, ...] = (5, 15, 30, 50), bins: int = 1,
               workers: int = 2, rooms: tuple[Room, ...] = ()) -> RegionFit:
    """Fly ``episodes`` sessions per planner and tag count, and fit σ at ``level``.

    With ``rooms``, session i of each planner and tag count flies in room
    i mod len(rooms) (the simulator's floor and surface reflections), so the
    spread holds across rooms and not only in the configuration's own.
    """
    jobs = [(config, p, n, i, rooms[i % len(rooms)] if rooms else None)
            for p in planners for n in tags for i in range(episodes)]
    if workers > 1:
        with single_threaded_children() as context, \
                ProcessPoolExecutor(workers, mp_context=context) as pool:
            runs = list(pool.map(_episode, jobs))
    else:
        runs = [_episode(job) for job in jobs]
    data = np.concatenate(runs)
    step, score, coherence = data[:, 0], data[:, 1], data[:, 3]
    edges = np.quantile(coherence, np.arange(1, bins) / bins) if bins > 1 else np.zeros(0)
    which = np.searchsorted(edges, coherence, side="right")
    sigmas = np.array([np.quantile(score[which == b], level) / _z(level) for b in range(bins)])
    sigmas = np.maximum.accumulate(sigmas[::-1])[::-1]  # never tighter for a less coherent peak
    held = score <= sigmas[which] * _z(level)
    owner = np.concatenate([np.full(len(r), job[1]) for job, r in zip(jobs, runs, strict=True)])
    by_planner = {}
    for p in planners:
        mine, done = owner == p, (owner == p) & (data[:, 2] > 0)
        by_planner[p] = (float(np.mean(held[mine])) if mine.any() else float("nan"),
                         float(np.mean(held[done])) if done.any() else float("nan"))
    return RegionFit(
        config, len(jobs), level, tuple(float(e) for e in edges), tuple(float(s) for s in sigmas),
        len(score), by_planner, tuple(float(np.mean(held[step == k])) for k in np.unique(step)),
        tuple((p, float(np.mean(score <= sigmas[which] * _z(p))))
              for p in (0.5, 0.7, 0.8, 0.9, 0.95, 0.99)))
