"""The evaluation's Markdown report: one table per planner, beside the thesis' numbers."""

from __future__ import annotations

from pathlib import Path

from rlsar.experiments.results import THESIS_DISTANCE_M, THESIS_ERROR_M, Evaluation, summary
from rlsar.records import atomic_path


def table(data: Evaluation) -> str:
    """The per-planner table in Markdown."""
    head = ("| planner | rounds | mean 3D error [m] | median [m] | p90 [m] | mean distance [m] "
            "| p90 distance [m] | every tag converged | tags converged (mean) | thesis distance [m] |")
    lines = [head, "|" + "---|" * 10]
    for planner, rounds in data.by_planner().items():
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


def write_report(data: Evaluation, path: Path, figures: list[Path]) -> None:
    """Write ``report.md``: settings of the run, the table, the figures."""
    lines = [
        f"# Evaluation: {data.scene}",
        "",
        f"{data.rounds} rounds per planner, seeds {data.seed}–"
        f"{data.seed + data.rounds - 1}, step limit {data.max_steps}.",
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
