"""The evaluation's Markdown report: one table per planner, beside the thesis' numbers."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from rlsar.experiments.figures import by_planner, final_errors
from rlsar.records import atomic_path

THESIS_DISTANCE_M = {"ppo": 19.14, "random": 35.59, "spiral": 57.26}  # thesis Fig. 6-5
THESIS_ERROR_M = {"mean": 0.244, "p90": 0.349}  # thesis §6.1


def summary(rounds: list[dict[str, Any]]) -> dict[str, float]:
    """The report's numbers for one planner's rounds."""
    err = np.linalg.norm(final_errors(rounds), axis=1)
    dist = np.array([r["total_distance_m"] for r in rounds])
    return {
        "rounds": len(rounds),
        "mean_error_m": float(err.mean()) if err.size else float("nan"),
        "median_error_m": float(np.median(err)) if err.size else float("nan"),
        "p90_error_m": float(np.percentile(err, 90)) if err.size else float("nan"),
        "mean_distance_m": float(dist.mean()),
        "p90_distance_m": float(np.percentile(dist, 90)),
        "all_converged_share": float(np.mean([r["all_converged"] for r in rounds])),
        "converged_tags_mean": float(np.mean([r["converged"] for r in rounds])),
    }


def table(data: dict[str, Any]) -> str:
    """The per-planner table in Markdown."""
    head = ("| planner | rounds | mean 3D error [m] | median [m] | p90 [m] | mean distance [m] "
            "| p90 distance [m] | every tag converged | tags converged (mean) | thesis distance [m] |")
    lines = [head, "|" + "---|" * 10]
    for planner, rounds in by_planner(data).items():
        if not rounds:
            continue
        s = summary(rounds)
        thesis = THESIS_DISTANCE_M.get(planner)
        lines.append(
            f"| {planner} | {s['rounds']} | {s['mean_error_m']:.3f} | {s['median_error_m']:.3f} "
            f"| {s['p90_error_m']:.3f} | {s['mean_distance_m']:.2f} | {s['p90_distance_m']:.2f} "
            f"| {100 * s['all_converged_share']:.0f} % | {s['converged_tags_mean']:.1f} "
            f"| {'' if thesis is None else f'{thesis:.2f}'} |"
        )
    return "\n".join(lines)


def write_report(data: dict[str, Any], path: Path, figures: list[Path]) -> None:
    """Write ``report.md``: settings of the run, the table, the figures."""
    lines = [
        f"# Evaluation: {data['scene']}",
        "",
        f"{data['rounds']} rounds per planner, seeds {data['seed']}–"
        f"{data['seed'] + data['rounds'] - 1}, step limit {data['max_steps']}.",
        "",
        table(data),
        "",
        f"Thesis (§6.1, real store): mean 3D error {THESIS_ERROR_M['mean']} m, "
        f"90th percentile {THESIS_ERROR_M['p90']} m; distances RL 19.14 m, random 35.59 m, "
        "spiral 57.26 m. `random-nofilter` is the random planner without the maximum-gap "
        "filter (Fig. 5-2).",
        "",
    ]
    lines += [f"![{f.stem}]({f.name})" for f in figures]
    with atomic_path(path) as tmp:
        tmp.write_text("\n".join(lines) + "\n")
