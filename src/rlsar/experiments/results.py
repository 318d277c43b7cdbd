"""The evaluation's data: one :class:`RoundResult` per episode, and the per-planner summaries.

Plain numbers only, so that results can be written as JSON, read back, put
in tables and plotted without the simulator. :mod:`.evaluate` makes them,
:mod:`.report` and :mod:`.figures` read them; none of those three imports
another through this module's back door.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from statistics import NormalDist
from typing import Any

import numpy as np

NO_FILTER = "random-nofilter"  # random planner without the maximum-gap filter (thesis §5.2)
THESIS_DISTANCE_M = {"ppo": 19.14, "random": 35.59, "spiral": 57.26}  # thesis Fig. 6-5
THESIS_ERROR_M = {"mean": 0.244, "p90": 0.349}  # thesis §6.1
SCORE_CAP = 1e6  # a box of size 0 around a wrong estimate scores this (JSON has no infinity)
MIN_STEP_SAMPLES = 60  # a step with fewer located tags (four rounds of 15) has no "lowest step" share
NOMINAL_LEVELS = (0.5, 0.6, 0.7, 0.8, 0.9, 0.95, 0.99)  # of the calibration figure and table


def box_score(error: Sequence[float], sizes: Sequence[float]) -> float:
    """Largest |error| over the box's half-size along x, y, z: the box holds the tag when ≤ 1.

    An unbounded axis holds anything (0); a zero-size axis holds only an exact
    estimate, and otherwise scores ``SCORE_CAP``.
    """
    worst = 0.0
    for e, size in zip(error, sizes, strict=True):
        half = size / 2
        if math.isinf(half):
            continue
        ratio = abs(e) / half if half > 0 else (0.0 if e == 0 else SCORE_CAP)
        worst = max(worst, ratio)
    return float(min(worst, SCORE_CAP))


def _json_safe(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, list):
        return [_json_safe(v) for v in value]
    return value


@dataclass(frozen=True)
class RoundResult:
    """One round: one planner's episode on one scene with one seed.

    Attributes:
        planner: the planner's name (or :data:`NO_FILTER`).
        round: round number, from 0.
        seed: the episode's seed.
        scene: the scene's name.
        steps: planner steps after τ_init.
        total_distance_m: distance flown, τ_init included [m].
        all_converged: whether every target met eq. 3.13.
        converged: targets that met eq. 3.13.
        errors: estimate minus truth per target [m], (x, y, z); NaN where never located.
        los: whether each target is in line of sight.
        curve: (distance so far [m], mean 3D error [m]) after each scan (Fig. 6-3).
        metrics: per located tag and scan, (DoP, c_x [m], x aperture [m], |x error| [m],
            3D error [m]); recorded for the random planner only (Fig. 5-1).
        coverage: per located tag and scan, (step, region score, interval score):
            :func:`box_score` of the reported region and of the thesis interval.
        final: per target at the end, (region score, interval score, converged);
            ``None`` scores for a tag never located.
    """

    planner: str
    round: int
    seed: int
    scene: str
    steps: int
    total_distance_m: float
    all_converged: bool
    converged: int
    errors: list[list[float]]
    los: list[bool]
    curve: list[list[float]]
    metrics: list[list[float]]
    coverage: list[list[float]] = field(default_factory=list)
    final: list[list[Any]] = field(default_factory=list)

    def to_json(self) -> dict[str, Any]:
        """The round as an object of ``results.json`` (NaN and infinity as null)."""
        return {k: _json_safe(v) for k, v in dataclasses.asdict(self).items()}

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> RoundResult:
        """A round read back from ``results.json`` (files from before coverage too)."""
        return cls(**{f.name: data[f.name] for f in dataclasses.fields(cls) if f.name in data})


@dataclass(frozen=True)
class Evaluation:
    """Every round of one ``rlsar evaluate`` run and how it was set up."""

    planners: list[str]
    rounds: int
    seed: int
    max_steps: int
    scene: str
    results: list[RoundResult]
    region_level: float = 0.9
    box: str = "interval"

    def to_json(self) -> dict[str, Any]:
        """The content of ``results.json``."""
        out = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        out["results"] = [r.to_json() for r in self.results]
        return out

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> Evaluation:
        """An evaluation read back from ``results.json``."""
        return cls(list(data["planners"]), data["rounds"], data["seed"], data["max_steps"],
                   data["scene"], [RoundResult.from_json(r) for r in data["results"]],
                   data.get("region_level", 0.9), data.get("box", "interval"))

    def by_planner(self) -> dict[str, list[RoundResult]]:
        """Rounds grouped by planner, in the order the planners were given (variants last)."""
        out: dict[str, list[RoundResult]] = {p: [] for p in self.planners}
        for r in self.results:
            out.setdefault(r.planner, []).append(r)
        return out


def final_errors(rounds: Sequence[RoundResult]) -> np.ndarray:
    """Estimate minus truth of every tag of every round, shape (n, 3); unlocated tags dropped."""
    rows = np.array([e for r in rounds for e in r.errors], dtype=float).reshape(-1, 3)
    return rows[~np.isnan(rows).any(axis=1)]


def converged_errors(rounds: Sequence[RoundResult]) -> np.ndarray:
    """3D error [m] of every tag that converged, at its latched estimate."""
    out = [float(np.linalg.norm(e)) for r in rounds for e, f in zip(r.errors, r.final, strict=False)
           if f[2] and e[0] is not None and not np.isnan(np.asarray(e, dtype=float)).any()]
    return np.array(out)


def _share_below(scores: Sequence[float | None], threshold: float = 1.0) -> float:
    values = np.array([s for s in scores if s is not None], dtype=float)
    return float(np.mean(values <= threshold)) if values.size else float("nan")


def coverage_summary(rounds: Sequence[RoundResult]) -> dict[str, float]:
    """How often the reported boxes hold the truth.

    ``*_every_step``: every located tag after every scan; ``region_lowest_step``:
    the lowest share over the steps with at least ``MIN_STEP_SAMPLES`` located
    tags; ``*_converged``: the tags that converged, at their latched estimates.
    """
    rows = np.array([c for r in rounds for c in r.coverage], dtype=float).reshape(-1, 3)
    finals = [f for r in rounds for f in r.final if f[2]]
    steps = [rows[rows[:, 0] == k, 1] for k in np.unique(rows[:, 0])]
    per_step = [float(np.mean(v <= 1.0)) for v in steps if v.size >= MIN_STEP_SAMPLES]
    return {
        "region_every_step": float(np.mean(rows[:, 1] <= 1.0)) if len(rows) else float("nan"),
        "region_lowest_step": min(per_step) if per_step else float("nan"),
        "interval_every_step": float(np.mean(rows[:, 2] <= 1.0)) if len(rows) else float("nan"),
        "region_converged": _share_below([f[0] for f in finals]),
        "interval_converged": _share_below([f[1] for f in finals]),
        "converged_tags": float(len(finals)),
    }


def nominal_scale(level: float, region_level: float) -> float:
    """Size of the region at nominal ``level`` over its size at ``region_level`` (normal model)."""
    def z(p: float) -> float:
        return NormalDist().inv_cdf((1.0 + p ** (1.0 / 3.0)) / 2.0)

    return z(level) / z(region_level)


def calibration_curve(rounds: Sequence[RoundResult], region_level: float) -> list[tuple[float, float]]:
    """(nominal, measured) coverage of the region at each of ``NOMINAL_LEVELS``, every step."""
    scores = np.array([c[1] for r in rounds for c in r.coverage], dtype=float)
    if not scores.size:
        return []
    return [(p, float(np.mean(scores <= nominal_scale(p, region_level)))) for p in NOMINAL_LEVELS]


def summary(rounds: Sequence[RoundResult]) -> dict[str, float]:
    """The report's numbers for one planner's rounds."""
    err = np.linalg.norm(final_errors(rounds), axis=1)
    dist = np.array([r.total_distance_m for r in rounds])
    conv = converged_errors(rounds)
    return {
        "rounds": len(rounds),
        "mean_error_m": float(err.mean()) if err.size else float("nan"),
        "median_error_m": float(np.median(err)) if err.size else float("nan"),
        "p90_error_m": float(np.percentile(err, 90)) if err.size else float("nan"),
        "mean_distance_m": float(dist.mean()),
        "p90_distance_m": float(np.percentile(dist, 90)),
        "all_converged_share": float(np.mean([r.all_converged for r in rounds])),
        "converged_tags_mean": float(np.mean([r.converged for r in rounds])),
        "converged_error_mean_m": float(conv.mean()) if conv.size else float("nan"),
        "converged_error_p90_m": float(np.percentile(conv, 90)) if conv.size else float("nan"),
    }


def paired_difference(a: Sequence[float], b: Sequence[float]) -> tuple[float, float]:
    """Mean of the per-round differences b − a and its standard error (σ/√n).

    Round i of two planners flies the same scene with the same seed, so the
    differences pair; with fewer than two rounds the standard error is 0.
    """
    d = np.asarray(b, dtype=float) - np.asarray(a, dtype=float)
    if d.size == 0:
        raise ValueError("no rounds to compare")
    se = float(d.std(ddof=1) / math.sqrt(d.size)) if d.size > 1 else 0.0
    return float(d.mean()), se
