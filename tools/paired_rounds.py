"""Paired comparison of two planners on the same rounds: is a difference more than the rounds' noise?

    python tools/paired_rounds.py RESULTS_A.json[:PLANNER] RESULTS_B.json[:PLANNER]

Each argument is an ``rlsar evaluate`` results.json (and, when it holds
several planners, the planner's name). Rounds of the same seed fly the same
scene, so the per-round differences B − A of tags converged and of distance
are paired; the script prints their means with the standard error of the
mean (σ/√n) over the seeds both flew, so that a difference of a few tenths
of a tag can be read against what ten or thirty rounds resolve. Where the
rounds' scenes differ in size (``train --seeds``' held-out scenes), the
means are also given per band of tag counts.
"""

from __future__ import annotations

import json
import sys

from rlsar.experiments.results import paired_difference

SIZE_BANDS = ((1, 20), (21, 35), (36, 10**6))  # tags per scene


def _rounds(arg: str) -> tuple[str, dict[int, tuple[int, float, int]]]:
    path, _, name = arg.partition(".json:")
    path = path if path.endswith(".json") else path + ".json"
    results = json.load(open(path))["results"]
    names = sorted({r["planner"] for r in results})
    planner = name or names[0]
    if planner not in names:
        raise SystemExit(f"{path}: no planner {planner!r} (has {', '.join(names)})")
    if not name and len(names) > 1:
        raise SystemExit(f"{path}: holds {', '.join(names)}; name one as {path}:PLANNER")
    return planner, {r["seed"]: (int(r["converged"]), float(r["total_distance_m"]), len(r["errors"]))
                     for r in results if r["planner"] == planner}


def main() -> None:
    (name_a, a), (name_b, b) = (_rounds(arg) for arg in sys.argv[1:3])
    seeds = sorted(set(a) & set(b))
    if not seeds:
        raise SystemExit("the two results share no round seed")
    for label, i in (("tags converged", 0), ("distance [m]", 1)):
        va, vb = [a[s][i] for s in seeds], [b[s][i] for s in seeds]
        ma, mb = sum(va) / len(va), sum(vb) / len(vb)
        d, se = paired_difference(va, vb)
        print(f"{label}: A {ma:.2f}  B {mb:.2f}  B - A {d:+.2f} ± {se:.2f} (s.e., {len(seeds)} rounds)")
    sizes = {a[s][2] for s in seeds}
    for lo, hi in SIZE_BANDS if len(sizes) > 1 else ():
        band = [s for s in seeds if lo <= a[s][2] <= hi]
        if band:
            k = len(band)
            print(f"  {lo}-{min(hi, max(sizes))} tags ({k} rounds): "
                  f"A {sum(a[s][0] for s in band) / k:.1f} tags in {sum(a[s][1] for s in band) / k:.1f} m, "
                  f"B {sum(b[s][0] for s in band) / k:.1f} tags in {sum(b[s][1] for s in band) / k:.1f} m")
    print(f"A = {name_a}\nB = {name_b}")


if __name__ == "__main__":
    main()
