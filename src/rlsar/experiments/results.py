"""The evaluation's data: one :class:`RoundResult` per episode, and the per-planner summaries.

Plain numbers only, so that results can be written as JSON, read back, put
in tables and plotted without the simulator. :mod:`.evaluate` makes them,
:mod:`.report` and :mod:`.figures` read them; none of those three imports
another through this module's back door.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

NO_FILTER = "random-nofilter"  # random planner without the maximum-gap filter (thesis §5.2)
THESIS_DISTANCE_M = {"ppo": 19.14, "random": 35.59, "spiral": 57.26}  # thesis Fig. 6-5
THESIS_ERROR_M = {"mean": 0.244, "p90": 0.349}  # thesis §6.1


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

    def to_json(self) -> dict[str, Any]:
        """The round as an object of ``results.json``."""
        return dataclasses.asdict(self)

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> RoundResult:
        """A round read back from ``results.json``."""
        return cls(**{f.name: data[f.name] for f in dataclasses.fields(cls)})


@dataclass(frozen=True)
class Evaluation:
    """Every round of one ``rlsar evaluate`` run and how it was set up."""

    planners: list[str]
    rounds: int
    seed: int
    max_steps: int
    scene: str
    results: list[RoundResult]

    def to_json(self) -> dict[str, Any]:
        """The content of ``results.json``."""
        out = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        out["results"] = [r.to_json() for r in self.results]
        return out

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> Evaluation:
        """An evaluation read back from ``results.json``."""
        return cls(list(data["planners"]), data["rounds"], data["seed"], data["max_steps"],
                   data["scene"], [RoundResult.from_json(r) for r in data["results"]])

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


def summary(rounds: Sequence[RoundResult]) -> dict[str, float]:
    """The report's numbers for one planner's rounds."""
    err = np.linalg.norm(final_errors(rounds), axis=1)
    dist = np.array([r.total_distance_m for r in rounds])
    return {
        "rounds": len(rounds),
        "mean_error_m": float(err.mean()) if err.size else float("nan"),
        "median_error_m": float(np.median(err)) if err.size else float("nan"),
        "p90_error_m": float(np.percentile(err, 90)) if err.size else float("nan"),
        "mean_distance_m": float(dist.mean()),
        "p90_distance_m": float(np.percentile(dist, 90)),
        "all_converged_share": float(np.mean([r.all_converged for r in rounds])),
        "converged_tags_mean": float(np.mean([r.converged for r in rounds])),
    }
