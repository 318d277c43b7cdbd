"""How many tags a session finds, and how honest their regions are (issue "Every tag found").

    python tools/tags_found.py CONFIG PLANNERS [ROUNDS] [TAGS] [SIM]

Flies each planner of PLANNERS (comma-separated) on ROUNDS held-out random
scenes (default 10; the evaluation stream from seed 50000, tags off the grid
points) of TAGS tags (default 15) for up to 20 steps, and prints per planner:
the share of tags converged at the end and after τ_init alone, how often the
reported region holds the true position (every located tag after every scan,
the lowest step with 60 or more of them, and the estimates that met eq. 3.13),
the 3D error of those estimates (mean, p90) and the mean distance. SIM
overrides simulator settings, e.g. ``floor_reflection=0.5,surface_reflection=0.1``,
to show that a result does not hang on the simulated coefficients.
"""

from __future__ import annotations

import sys
from concurrent.futures import ProcessPoolExecutor

import numpy as np

from rlsar.config import load_settings
from rlsar.experiments.episode import run_episode
from rlsar.experiments.results import MIN_STEP_SAMPLES, box_score
from rlsar.session import StepEvent
from rlsar.sim.scene import evaluation_scenes

SEED = 50_000


def _round(args: tuple[str, str, int, int, dict[str, float]]) -> dict:
    config, planner, index, n_tags, sim = args
    scene = evaluation_scenes(1, SEED + index, n_tags)[0]
    settings = load_settings(config)
    if sim:
        settings = settings.replace("sim", **sim)
    truth = {t.epc: np.array([t.x, t.y, t.z]) for t in scene.tags}
    steps: list[tuple[int, float]] = []
    after_tau = []

    def on_event(event: StepEvent) -> None:
        if event.step == 0:
            after_tau.append(event.converged)
        for e in event.estimates:
            if e.position is not None:
                steps.append((event.step, box_score(np.subtract(e.position, truth[e.epc]), e.region)))

    episode = run_episode(scene, settings, planner, SEED + index, listeners=[on_event],
                          keep_events=False)
    final = [(float(np.linalg.norm(np.subtract(e.position, truth[e.epc]))),
              box_score(np.subtract(e.position, truth[e.epc]), e.region))
             for e in episode.result.estimates if e.converged]
    return {"steps": steps, "final": final, "tags": n_tags, "tau": after_tau[0],
            "distance": episode.result.distance_m}


def _summary(planner: str, rounds: list[dict]) -> str:
    tags = sum(r["tags"] for r in rounds)
    final = [f for r in rounds for f in r["final"]]
    steps = np.array([s for r in rounds for s in r["steps"]]).reshape(-1, 2)
    held = steps[:, 1] <= 1.0
    per_step = [held[steps[:, 0] == k].mean() for k in np.unique(steps[:, 0])
                if np.sum(steps[:, 0] == k) >= MIN_STEP_SAMPLES]
    error = np.array([f[0] for f in final]) if final else np.array([np.nan])
    at_convergence = np.mean([f[1] <= 1.0 for f in final]) if final else float("nan")
    return (f"| {planner} | {len(rounds)} | {len(final) / tags:.1%} | "
            f"{sum(r['tau'] for r in rounds) / tags:.1%} | {held.mean():.1%} | "
            f"{min(per_step):.1%} | {at_convergence:.1%} | {np.mean(error):.3f} | "
            f"{np.quantile(error, 0.9):.3f} | {np.mean([r['distance'] for r in rounds]):.1f} |")


def main() -> None:
    config, planners = sys.argv[1], sys.argv[2].split(",")
    rounds = int(sys.argv[3]) if len(sys.argv) > 3 else 10
    n_tags = int(sys.argv[4]) if len(sys.argv) > 4 else 15
    sim = {}
    if len(sys.argv) > 5 and sys.argv[5]:
        sim = {k: float(v) for k, v in (kv.split("=") for kv in sys.argv[5].split(","))}
    jobs = [(config, p, i, n_tags, sim) for p in planners for i in range(rounds)]
    with ProcessPoolExecutor(2) as pool:
        results = list(pool.map(_round, jobs))
    print(f"`{config}`, {n_tags} tags{', ' + sys.argv[5] if sim else ''}:\n")
    print("| planner | rounds | converged | after τ_init | region holds the tag, every step | "
          "lowest step | at convergence | error at convergence, mean [m] | p90 [m] | distance [m] |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for p in planners:
        print(_summary(p, [r for job, r in zip(jobs, results, strict=True) if job[1] == p]))


if __name__ == "__main__":
    main()
