"""Pick among trained policies by `rlsar train --seeds`' rule, e.g. a training's checkpoints.

    python benchmarks/pick_policy.py OUT CONFIG ROUNDS [LABEL=]POLICY.zip ...

Flies every policy on the held-out random scenes (the evaluation stream from
seed 50000, which no training episode draws) in every world of CONFIG's
``[train] worlds``, applies the same pick as ``train --seeds``, prints each
candidate's figures per world, and copies the winner with its ``policy.json``
into OUT, its ``selection`` entry holding every candidate's figures
(``seed`` there is the candidate's number, ``candidates`` its label, by
default its file name).
"""

from __future__ import annotations

import json
import shutil
import sys
from pathlib import Path

from rlsar.config import load_settings
from rlsar.experiments.selection import held_out_figures, pick, selection_record


def main() -> None:
    out, config, rounds = Path(sys.argv[1]), sys.argv[2], int(sys.argv[3])
    labels, policies = {}, {}
    for i, arg in enumerate(sys.argv[4:]):
        label, _, path = arg.rpartition("=")
        policies[i] = Path(path).resolve()
        labels[i] = label or f"{policies[i].parent.name}/{policies[i].name}"
    settings = load_settings(config)
    figures = held_out_figures(policies, settings, out, rounds=rounds)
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
