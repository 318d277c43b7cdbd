"""Planner tables of docs/history.md from several ``rlsar evaluate`` runs of one scene and config.

    python tools/planner_tables.py [--reference PLANNER] DIR[=NAME] [DIR[=NAME] ...]

Every DIR holds a ``results.json`` (``=NAME`` renames its ``ppo`` planner, e.g.
the runs of a policy made while it shipped, as ``ppo``); runs made with the same ``--seed`` share
round i's seed and scene, so their rounds can stand side by side. Every
ratio compares the same rounds: ``÷ hindsight`` uses the rounds the
hindsight bound flew, ``÷ ppo`` (a baseline's distance over PPO's, as the
planner issue's criteria put it) the rounds the reference planner flew
(``ppo`` unless ``--reference`` names another, e.g. ``ppo:PATH``).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

from rlsar.experiments.results import Evaluation, RoundResult, coverage_summary, summary


def _mean_distance(rounds: list[RoundResult], keep: set[int]) -> float:
    chosen = [r.total_distance_m for r in rounds if r.round in keep]
    return float(np.mean(chosen)) if chosen else float("nan")


def main() -> None:
    args = sys.argv[1:]
    reference = "ppo"
    if args[:1] == ["--reference"]:
        reference, args = args[1], args[2:]
    by: dict[str, list[RoundResult]] = {}
    for arg in args:
        folder, _, rename = arg.partition("=")
        run = Evaluation.from_json(json.loads((Path(folder) / "results.json").read_text()))
        for planner, rounds in run.by_planner().items():
            by.setdefault(rename if rename and planner == "ppo" else planner, []).extend(rounds)
    bound = {r.round for r in by.get("hindsight", [])}
    ppo = {r.round for r in by.get(reference, [])}
    print("| planner | rounds | mean distance [m] | ÷ hindsight | ÷ ppo | tags converged (mean) "
          "| every tag converged | error at convergence, mean / p90 [m] | region holds the tag at "
          "convergence |")
    print("|" + "---|" * 9)
    for planner, rounds in by.items():
        if not rounds:
            continue
        s, c = summary(rounds), coverage_summary(rounds)
        ratio = "–"
        if bound and planner != "hindsight":
            ratio = f"{_mean_distance(rounds, bound) / _mean_distance(by['hindsight'], bound):.2f}"
        to_ppo = "–"
        if ppo and planner != reference:
            to_ppo = f"{_mean_distance(rounds, ppo) / _mean_distance(by[reference], ppo):.2f}"
        print(f"| {planner} | {s['rounds']} | {s['mean_distance_m']:.2f} | {ratio} | {to_ppo} "
              f"| {s['converged_tags_mean']:.1f} | {100 * s['all_converged_share']:.0f} % "
              f"| {s['converged_error_mean_m']:.3f} / {s['converged_error_p90_m']:.3f} "
              f"| {100 * c['region_converged']:.0f} % |")


if __name__ == "__main__":
    main()
