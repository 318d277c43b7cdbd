"""The evaluation's Markdown report: one table per planner, beside the thesis' numbers."""

from __future__ import annotations

from pathlib import Path

from rlsar.experiments.results import (
    THESIS_DISTANCE_M,
    THESIS_ERROR_M,
    Evaluation,
    calibration_curve,
    coverage_summary,
    summary,
)
from rlsar.records import atomic_path


def table(data: Evaluation) -> str:
    """The per-planner table in Markdown; with the bounds, each distance as a ratio to theirs."""
    by = data.by_planner()
    bound = by.get("hindsight")
    bound_m = summary(bound)["mean_distance_m"] if bound else None
    shortest = by.get("hindsight-distance")
    shortest_m = summary(shortest)["mean_distance_m"] if shortest else None
    head = ("| planner | rounds | mean 3D error [m] | median [m] | p90 [m] | mean distance [m] "
            "| p90 distance [m] | every tag converged | tags converged (mean) | thesis distance [m] |")
    cols = 10
    if bound_m:
        head += " ÷ hindsight |"
        cols += 1
    if shortest_m:
        head += " ÷ distance bound |"
        cols += 1
    lines = [head, "|" + "---|" * cols]
    for planner, rounds in by.items():
        if not rounds:
            continue
        s = summary(rounds)
        thesis = THESIS_DISTANCE_M.get(planner)
        line = (
            f"| {planner} | {s['rounds']} | {s['mean_error_m']:.3f} | {s['median_error_m']:.3f} "
            f"| {s['p90_error_m']:.3f} | {s['mean_distance_m']:.2f} | {s['p90_distance_m']:.2f} "
            f"| {100 * s['all_converged_share']:.0f} % | {s['converged_tags_mean']:.1f} "
            f"| {'' if thesis is None else f'{thesis:.2f}'} |"
        )
        if bound_m:
            line += f" {s['mean_distance_m'] / bound_m:.2f} |"
        if shortest_m:
            line += f" {s['mean_distance_m'] / shortest_m:.2f} |"
        lines.append(line)
    return "\n".join(lines)


def _pct(value: float) -> str:
    return "–" if value != value else f"{100 * value:.0f} %"


def coverage_table(data: Evaluation) -> str:
    """Per planner: how often the region and the thesis interval hold the true position."""
    head = ("| planner | region holds the tag, every step | lowest step | at convergence "
            "| interval holds it, every step | at convergence | converged tags "
            "| error at convergence, mean [m] | p90 [m] |")
    lines = [head, "|" + "---|" * 9]
    for planner, rounds in data.by_planner().items():
        if not rounds:
            continue
        c, s = coverage_summary(rounds), summary(rounds)
        lines.append(
            f"| {planner} | {_pct(c['region_every_step'])} | {_pct(c['region_lowest_step'])} "
            f"| {_pct(c['region_converged'])} | {_pct(c['interval_every_step'])} "
            f"| {_pct(c['interval_converged'])} | {c['converged_tags']:.0f} "
            f"| {s['converged_error_mean_m']:.3f} | {s['converged_error_p90_m']:.3f} |")
    return "\n".join(lines)


def calibration_table(data: Evaluation) -> str:
    """Nominal against measured coverage of the region, every step, per planner."""
    groups = {p: calibration_curve(r, data.region_level) for p, r in data.by_planner().items() if r}
    levels = [p for p, _ in next(iter(groups.values()), [])]
    lines = ["| planner | " + " | ".join(f"{p:.2f}" for p in levels) + " |",
             "|" + "---|" * (len(levels) + 1)]
    for planner, curve in groups.items():
        lines.append(f"| {planner} | " + " | ".join(f"{m:.3f}" for _, m in curve) + " |")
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
        "## Does the reported box hold the tag?",
        "",
        f"The region is the box rlsar reports around each estimate, sized to hold the tag for "
        f"{100 * data.region_level:.0f} % of tags; the interval is the thesis' −0.75 dB span of "
        f"voxel centres, read as a box of that size around the estimate (§3.2.4). "
        f"Eq. 3.13 bounded the {data.box} in this run.",
        "",
        coverage_table(data),
        "",
        "Nominal against measured coverage of the region (every located tag after every scan):",
        "",
        calibration_table(data),
        "",
    ]
    lines += [f"![{f.stem}]({f.name})" for f in figures]
    with atomic_path(path) as tmp:
        tmp.write_text("\n".join(lines) + "\n")
