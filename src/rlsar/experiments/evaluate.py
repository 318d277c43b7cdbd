"""The thesis evaluation (§4.3, chapters 5 and 6) in simulation: rounds, tables, figures.

Each round is one simulated episode of one planner with its own seed. Rounds
run in parallel worker processes; each returns plain numbers (final errors,
distance, per-step traces), so the results can be written as JSON and
plotted without the simulator.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from rlsar.config import Settings
from rlsar.experiments import report
from rlsar.experiments.episode import run_episode
from rlsar.experiments.results import NO_FILTER, Evaluation, RoundResult, box_score
from rlsar.records import Scene, write_json
from rlsar.session import DEFAULT_MAX_STEPS, StepEvent
from rlsar.workers import parallel_map

SCORE_DIGITS = 4  # decimals of the coverage scores kept in results.json


@dataclass(frozen=True)
class RoundSpec:
    """One episode to run: planner, round number and seed."""

    planner: str
    index: int
    seed: int


def round_specs(planners: Sequence[str], rounds: int, seed: int) -> list[RoundSpec]:
    """Rounds of every planner; round i of every planner shares seed + i (same reader draws)."""
    specs = [RoundSpec(p, i, seed + i) for p in planners for i in range(rounds)]
    if "random" in planners:
        specs += [RoundSpec(NO_FILTER, i, seed + i) for i in range(rounds)]
    return specs


def run_round(spec: RoundSpec, scene: Scene, settings: Settings, max_steps: int) -> RoundResult:
    """Run one round and reduce it to numbers (see :func:`evaluate`)."""
    truth = {t.epc: np.array([t.x, t.y, t.z]) for t in scene.tags}
    planner = spec.planner
    if planner == NO_FILTER:
        planner = "random"
        settings = settings.replace("sar", max_gap_wavelengths=math.inf)
    curve: list[list[float]] = []
    metrics: list[list[float]] = []
    coverage: list[list[float]] = []
    session_localizer: list[Any] = []  # filled by the hook before the first scan

    def on_event(event: StepEvent) -> None:
        errs = [np.linalg.norm(np.subtract(e.position, truth[e.epc]))
                for e in event.estimates if e.position is not None]
        if errs:
            curve.append([event.distance_m, float(np.mean(errs))])
        for e in event.estimates:
            if e.position is not None:
                err = np.subtract(e.position, truth[e.epc])
                coverage.append([event.step, round(box_score(err, e.region), SCORE_DIGITS),
                                 round(box_score(err, e.interval), SCORE_DIGITS)])
        if planner == "random":
            for e in session_localizer[0].estimates():
                if e.position is None:
                    continue
                ant = session_localizer[0].antenna_positions(e.epc)
                err = np.subtract(e.position, truth[e.epc])
                metrics.append([e.dop, e.interval[0], float(np.ptp(ant[:, 0])),
                                abs(err[0]), float(np.linalg.norm(err))])

    ep = run_episode(scene, settings, planner, spec.seed, max_steps=max_steps,
                     listeners=[on_event], keep_events=False,
                     session_hook=lambda session: session_localizer.append(session.localizer))
    errors = ep.errors()
    final = [[None, None, False] if e.position is None else
             [box_score(err, e.region), box_score(err, e.interval), e.converged]
             for e, err in zip(ep.result.estimates, errors, strict=True)]
    return RoundResult(
        planner=spec.planner,
        round=spec.index,
        seed=spec.seed,
        scene=scene.extra.get("name", "scene"),
        steps=ep.result.steps,
        total_distance_m=ep.result.distance_m,
        all_converged=ep.result.all_converged,
        converged=int(sum(e.converged for e in ep.result.estimates)),
        errors=errors.tolist(),
        los=[t.los for t in scene.tags],
        curve=curve,
        metrics=metrics,
        coverage=coverage,
        final=final,
    )


def _run_round_args(args: tuple[RoundSpec, Scene, Settings, int]) -> RoundResult:
    return run_round(*args)


def evaluate(
    scene: Scene | Sequence[Scene],
    settings: Settings,
    planners: Sequence[str],
    rounds: int,
    seed: int,
    out: str | Path,
    *,
    max_steps: int = DEFAULT_MAX_STEPS,
    workers: int | None = None,
    progress: Callable[[int, int], None] | None = None,
    ray_address: str | None = None,
) -> Evaluation:
    """Run every round, write ``results.json``, ``report.md`` and the figures into ``out``.

    ``scene`` is one scene for every round, or one scene per round (round i
    of every planner runs on scene i). Rounds run in a local process pool, or
    as tasks on a Ray cluster (``ray_address`` as ``ray.init`` takes it);
    every round is fixed by its seed, so both give the same results.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    specs = round_specs(planners, rounds, seed)
    scenes = [scene] * rounds if isinstance(scene, Scene) else list(scene)
    if len(scenes) != rounds:
        raise ValueError(f"{rounds} rounds need {rounds} scenes, got {len(scenes)}")
    jobs = [(s, scenes[s.index], settings, max_steps) for s in specs]
    results: list[RoundResult] = parallel_map(_run_round_args, jobs, workers=workers,
                                              ray_address=ray_address, progress=progress)
    results.sort(key=lambda r: (r.planner, r.round))
    data = Evaluation(list(planners), rounds, seed, max_steps, _scene_label(scenes), results,
                      settings.sar.region_level, settings.convergence.box)
    write_json(data.to_json(), out / "results.json", indent=None)  # MBs of numbers: compact
    from rlsar.experiments import figures  # matplotlib loads here, not with the rounds

    written = figures.write_all(data, out)
    report.write_report(data, out / "report.md", written)
    return data


def _scene_label(scenes: Sequence[Scene]) -> str:
    names = [s.extra.get("name", "scene") for s in scenes]
    if len(set(names)) == 1:
        return str(names[0])
    return f"{len(scenes)} scenes ({names[0]} … {names[-1]})"
