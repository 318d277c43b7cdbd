"""Pick among trained policies by `rlsar train --seeds`' rule, e.g. a training's checkpoints.

    python tools/pick_policy.py OUT CONFIG ROUNDS [LABEL=]POLICY.zip ...

Flies every policy on the held-out random scenes (the evaluation stream from
seed 50000, which no training episode draws, their tag counts spread over
CONFIG's ``[train] tags``) in every world of CONFIG's ``[train] worlds``,
applies the same pick as ``train --seeds``, prints each candidate's figures
per world, and copies the winner with its ``policy.json`` into OUT, its
``selection`` entry holding every candidate's figures (``seed`` there is the
candidate's number, ``candidates`` its label, by default its file name).

Each candidate's rounds and figures are kept in OUT/candidates/LABEL/; a later
call with the same policy file, CONFIG and ROUNDS reuses them, so candidates
can be flown as a training writes them and judged together at the end.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import re
import shutil
import sys
from pathlib import Path

from rlsar.config import Settings, load_settings
from rlsar.experiments.selection import SeedFigures, held_out_figures, pick, selection_record


def candidate_figures(label: str, policy: Path, settings: Settings, config: str, rounds: int,
                      out: Path) -> SeedFigures:
    """One candidate's held-out figures, flown once per policy file, configuration and round count."""
    folder = out / "candidates" / re.sub(r"[^A-Za-z0-9._-]+", "_", label)
    key = {"sha256": hashlib.sha256(policy.read_bytes()).hexdigest(), "config": config,
           "rounds": rounds}
    cache = folder / "figures.json"
    if cache.exists():
        kept = json.loads(cache.read_text())
        if kept["key"] == key:
            return SeedFigures(**kept["figures"])
    figures = held_out_figures({0: policy}, settings, folder, rounds=rounds)[0]
    folder.mkdir(parents=True, exist_ok=True)
    cache.write_text(json.dumps({"key": key, "label": label, "policy": str(policy),
                                 "figures": dataclasses.asdict(figures)}, indent=1) + "\n")
    return figures


def main() -> None:
    out, config, rounds = Path(sys.argv[1]), sys.argv[2], int(sys.argv[3])
    labels, policies = {}, {}
    for i, arg in enumerate(sys.argv[4:]):
        label, _, path = arg.rpartition("=")
        policies[i] = Path(path).resolve()
        labels[i] = label or f"{policies[i].parent.name}/{policies[i].name}"
    settings = load_settings(config)
    figures = [dataclasses.replace(candidate_figures(labels[i], policies[i], settings, config,
                                                     rounds, out), seed=i) for i in policies]
    winner = pick(figures)
    for f in figures:
        worlds = "  ".join(f"{w}: {v['mean_distance_m']:.2f} m, {v['all_converged_share']:.0%} all, "
                           f"{v['converged_tags_mean']:.1f} tags" for w, v in (f.worlds or {}).items())
        mark = "*" if f.seed == winner.seed else " "
        print(f"{mark} {f.seed}  {labels[f.seed]}  {worlds}")
    source = policies[winner.seed]
    shutil.copyfile(source, out / "policy.zip")
    meta = json.loads(source.with_suffix(".json").read_text())
    meta["selection"] = {**selection_record(winner, figures, settings, rounds),
                         "candidates": {str(i): label for i, label in labels.items()}}
    (out / "policy.json").write_text(json.dumps(meta, indent=2) + "\n")


if __name__ == "__main__":
    main()
