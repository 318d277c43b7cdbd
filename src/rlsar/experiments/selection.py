"""Several training seeds, one honest pick: ``rlsar train --seeds K``.

Two trainings of the same command can differ by metres of travel, so one seed
decides nothing. K policies are trained (seeds ``seed … seed + K − 1``, in
turn here or as tasks on a Ray cluster), each is flown on held-out random
scenes that no training episode saw (the evaluation scene stream, from
``HELD_OUT_SEED``, their tag counts spread over ``[train] tags``) in every
world of ``[train] worlds`` (both simulator presets by default), and
:func:`pick` keeps the least distance among the seeds that localize what the
best of them do, judged in each world and against the rounds' own noise.
Every seed's figures are reported and kept in the winner's ``policy.json``,
so the spread is visible.
"""

from __future__ import annotations

import json
import shutil
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from rlsar.config import DEFAULT_MAX_STEPS, Settings
from rlsar.experiments.evaluate import evaluate
from rlsar.experiments.results import paired_difference, summary
from rlsar.records.scene import Scene
from rlsar.sim.scene import evaluation_scenes

HELD_OUT_SEED = 50_000  # first seed of the held-out scenes (their own random stream)
MIN_ALL_CONVERGED = 0.95  # share of rounds with every tag converged a pick must reach
TIE_STANDARD_ERRORS = 2.0  # a tag deficit inside this many paired standard errors is a tie
POLICY_FILES = ("policy.zip", "policy.json", "learning_curve.png")


@dataclass(frozen=True)
class SeedFigures:
    """One trained seed on the held-out scenes."""

    seed: int
    mean_distance_m: float
    all_converged_share: float
    mean_error_m: float
    converged_tags_mean: float
    worlds: dict[str, dict[str, float]] | None = None  # the same figures in each world
    round_tags: dict[str, list[int]] | None = None  # per world: tags converged in each round


def _train_job(job: tuple[int, dict[str, Any]]) -> dict[str, bytes]:
    """Train one seed in a scratch folder and return its files (a Ray task may run anywhere)."""
    import tempfile

    from rlsar.planning.ppo import train

    seed, kwargs = job
    with tempfile.TemporaryDirectory(prefix=f"rlsar-seed-{seed}-") as scratch:
        if kwargs.get("init_from") is not None:  # travels as bytes: the node may not share a disk
            name, data = kwargs["init_from"]
            start = Path(scratch) / "init" / name
            start.parent.mkdir()
            start.write_bytes(data)
            kwargs = {**kwargs, "init_from": start}
        out = Path(scratch) / "out"
        train(out, seed=seed, **kwargs)
        return {name: (out / name).read_bytes() for name in POLICY_FILES if (out / name).exists()}


def train_seeds(out: Path, seeds: Sequence[int], *, ray_address: str | None = None,
                progress: Callable[[int, int], None] | None = None, **train_kwargs: Any) -> list[Path]:
    """Train every seed into ``out/seed-N/``; returns the policy paths."""
    if train_kwargs.get("init_from") is not None:
        start = Path(train_kwargs["init_from"])
        train_kwargs = {**train_kwargs, "init_from": (start.name, start.read_bytes())}
    jobs = [(s, train_kwargs) for s in seeds]
    if ray_address is not None:
        from rlsar.workers import ray_map

        files = ray_map(_train_job, jobs, ray_address, progress=progress,
                        num_cpus=float(train_kwargs.get("envs", 1)))
    else:
        files = []
        for i, job in enumerate(jobs):
            files.append(_train_job(job))
            if progress:
                progress(i + 1, len(jobs))
    paths = []
    for seed, content in zip(seeds, files, strict=True):
        folder = out / f"seed-{seed}"
        folder.mkdir(parents=True, exist_ok=True)
        for name, data in content.items():
            (folder / name).write_bytes(data)
        paths.append(folder / "policy.zip")
    return paths


def pick(figures: Sequence[SeedFigures]) -> SeedFigures:
    """The seed that localizes what the best do, with the least travel, world by world.

    In each world a seed stays in the running if it reaches
    ``MIN_ALL_CONVERGED`` all-converged rounds, or, in a world where no seed
    does (the realistic preset, large scenes), if it localizes as many tags as
    that world's leader up to the noise: the mean per-round deficit (rounds
    pair, they fly the same scenes) within ``TIE_STANDARD_ERRORS`` standard
    errors. Among the seeds in the running in every world the least distance
    wins, each world's distance divided by the least any of them flew there,
    so that the world with the longest flights does not decide alone. If no
    seed is in the running everywhere (each is behind in some world), the
    seeds in the running in the most worlds compete on tags first: each
    world's tags divided by its leader's, averaged over the worlds.
    """
    worlds = _per_world(figures)
    running = {w: _converging(worlds[w]) or _tied_on_tags(worlds[w]) for w in worlds}
    places = {f.seed: sum(f.seed in running[w] for w in worlds) for f in figures}
    kept = [f for f in figures if places[f.seed] == max(places.values())]
    least = {w: min(worlds[w][f.seed][0]["mean_distance_m"] for f in kept) for w in worlds}
    most = {w: max(v["converged_tags_mean"] for v, _ in worlds[w].values()) for w in worlds}

    def relative(f: SeedFigures, key: str, best: dict[str, float]) -> float:
        return float(np.mean([worlds[w][f.seed][0][key] / max(best[w], 1e-9) for w in worlds]))

    if max(places.values()) == len(worlds):
        return min(kept, key=lambda f: (relative(f, "mean_distance_m", least), f.seed))
    return min(kept, key=lambda f: (-relative(f, "converged_tags_mean", most),
                                    relative(f, "mean_distance_m", least), f.seed))


_World = dict[int, tuple[dict[str, float], list[int] | None]]


def _per_world(figures: Sequence[SeedFigures]) -> dict[str, _World]:
    """The figures by world and seed, with the per-round tags (one world "all" without ``worlds``)."""
    out: dict[str, _World] = {}
    for f in figures:
        own = f.worlds or {"all": {"mean_distance_m": f.mean_distance_m,
                                   "all_converged_share": f.all_converged_share,
                                   "converged_tags_mean": f.converged_tags_mean}}
        for w, values in own.items():
            out.setdefault(w, {})[f.seed] = (values, (f.round_tags or {}).get(w))
    return out


def _converging(world: _World) -> set[int]:
    return {s for s, (v, _) in world.items() if v["all_converged_share"] >= MIN_ALL_CONVERGED}


def _tied_on_tags(world: _World) -> set[int]:
    """Seeds whose tag deficit to the world's leader is inside the rounds' noise.

    With per-round tags the deficit's standard error is that of the paired
    differences; without them (or with one round) any deficit counts.
    """
    leader = max(world, key=lambda s: (world[s][0]["converged_tags_mean"], -s))
    best, best_rounds = world[leader]
    tied = set()
    for s, (v, rounds) in world.items():
        deficit, se = best["converged_tags_mean"] - v["converged_tags_mean"], 0.0
        if rounds is not None and best_rounds is not None and len(rounds) == len(best_rounds):
            deficit, se = paired_difference(rounds, best_rounds)
        if deficit <= TIE_STANDARD_ERRORS * se + 1e-9:
            tied.add(s)
    return tied


def held_out_tag_counts(rounds: int, settings: Settings) -> list[int]:
    """Round i's tag count: evenly spread over ``[train] tags``, so that every size is judged.

    The midpoints of ``rounds`` equal slices of the range, rounded: 10 rounds of
    the default 5-50 give 7, 11, 16, ... 48; a one-value range gives it every round.
    """
    lo, hi = (int(v) for v in settings.train.tags)
    return [int(round(lo - 0.5 + (hi - lo + 1) * (i + 0.5) / rounds)) for i in range(rounds)]


def held_out_scenes(rounds: int, settings: Settings) -> list[Scene]:
    """The held-out random scenes: scene i from seed ``HELD_OUT_SEED`` + i, of its tag count."""
    return [evaluation_scenes(1, HELD_OUT_SEED + i, n)[0]
            for i, n in enumerate(held_out_tag_counts(rounds, settings))]


def held_out_figures(policies: dict[int, Path], settings: Settings, out: Path, *, rounds: int,
                     max_steps: int = DEFAULT_MAX_STEPS, workers: int | None = None,
                     ray_address: str | None = None) -> list[SeedFigures]:
    """Fly each policy (keyed by its seed) on the held-out scenes in every training world.

    The rounds of each world are written under ``out/held-out/WORLD``.
    """
    from rlsar.planning.worlds import TrainingWorlds

    scenes = held_out_scenes(rounds, settings)
    names = {f"ppo:{path}": seed for seed, path in policies.items()}
    worlds = TrainingWorlds(settings)
    per_seed: dict[int, dict[str, dict[str, float]]] = {s: {} for s in policies}
    tags: dict[int, dict[str, list[int]]] = {s: {} for s in policies}
    for world, world_settings in zip(worlds.names, worlds.bases, strict=True):
        data = evaluate(scenes, world_settings, list(names), rounds, HELD_OUT_SEED,
                        out / "held-out" / world, max_steps=max_steps, workers=workers,
                        ray_address=ray_address)
        for name, rounds_of in data.by_planner().items():
            s = summary(rounds_of)
            per_seed[names[name]][world] = {k: s[k] for k in (
                "mean_distance_m", "all_converged_share", "mean_error_m", "converged_tags_mean")}
            tags[names[name]][world] = [r.converged for r in sorted(rounds_of, key=lambda r: r.seed)]
    figures = []
    for seed, by_world in per_seed.items():
        mean = {k: sum(f[k] for f in by_world.values()) / len(by_world)
                for k in next(iter(by_world.values()))}
        figures.append(SeedFigures(seed, mean["mean_distance_m"], mean["all_converged_share"],
                                   mean["mean_error_m"], mean["converged_tags_mean"], by_world,
                                   tags[seed]))
    return sorted(figures, key=lambda f: f.seed)


def selection_record(winner: SeedFigures, figures: Sequence[SeedFigures], settings: Settings,
                     rounds: int, max_steps: int = DEFAULT_MAX_STEPS) -> dict[str, Any]:
    """The ``selection`` entry of the winner's ``policy.json``: the rule, the scenes, every figure."""
    from rlsar.planning.worlds import TrainingWorlds

    return {
        "seed": winner.seed,
        "rule": f"per world: >= {MIN_ALL_CONVERGED:.0%} all-converged, or where no seed reaches it "
                f"tags within {TIE_STANDARD_ERRORS:g} paired s.e. of the most; then the least "
                f"distance relative to each world's least, averaged over the worlds (where no "
                f"seed passes in every world: the most tags relative to each world's most first)",
        "held_out": {"scenes": "random", "first_seed": HELD_OUT_SEED, "rounds": rounds,
                     "tags": held_out_tag_counts(rounds, settings),
                     "max_steps": max_steps, "worlds": list(TrainingWorlds(settings).names)},
        "seeds": [asdict(f) for f in figures]}


def select(out: Path, seeds: Sequence[int], settings: Settings, *, rounds: int,
           max_steps: int = DEFAULT_MAX_STEPS, workers: int | None = None,
           ray_address: str | None = None) -> tuple[SeedFigures, list[SeedFigures]]:
    """Fly every seed's policy on held-out scenes, pick one, and ship it into ``out``."""
    policies = {s: out / f"seed-{s}" / "policy.zip" for s in seeds}
    figures = held_out_figures(policies, settings, out, rounds=rounds, max_steps=max_steps,
                               workers=workers, ray_address=ray_address)
    winner = pick(figures)
    for name in POLICY_FILES:
        source = out / f"seed-{winner.seed}" / name
        if source.exists():
            shutil.copyfile(source, out / name)
    meta = json.loads((out / "policy.json").read_text())
    meta["selection"] = selection_record(winner, figures, settings, rounds, max_steps)
    (out / "policy.json").write_text(json.dumps(meta, indent=2) + "\n")
    return winner, figures
