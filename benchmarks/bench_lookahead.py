"""The lookahead planner's time per planning step against the time of the scan it plans.

    python benchmarks/bench_lookahead.py [STEPS] [TAGS]

For each scene size (5 and 15 tags on the thesis' 3 x 2 m track, 50 tags on
a 6 x 2 m one) and each number of imagined scenes (1 and the default 3), it
flies τ_init on a realistic held-out scene, then STEPS planner steps
(default 3), timing each call to ``next_setpoint`` (CPU time of this
process, one thread) and the scan it chose at the configured speed. It
prints the draws it used (fewer past ``MODEL_BUDGET``), the candidates per
step, the seconds per step, the milliseconds per candidate and draw, and
the worst step's ratio of planning to scanning time (the planner issue's
budget: at most 1). TAGS picks one scene size.
"""

from __future__ import annotations

import sys
import time

import numpy as np

from rlsar.config import load_settings
from rlsar.planning.lookahead import DRAWS, LookaheadPlanner
from rlsar.session import Session
from rlsar.sim.scanner import SimScanner
from rlsar.sim.scene import evaluation_scenes, settings_for_scene

SIZES = ((5, 3.0, 2.0), (15, 3.0, 2.0), (50, 6.0, 2.0))


def main() -> None:
    steps = int(sys.argv[1]) if len(sys.argv) > 1 else 3
    base = load_settings("realistic")
    from rlsar.experiments.episode import run_episode

    warm = evaluation_scenes(1, 61_000, 5)[0]  # compile the kernels before any timing
    run_episode(warm, base, "lookahead", 0, max_steps=1, keep_events=False)
    print("| tags | track [m] | draws (used) | candidates per step | s per step | ms per candidate "
          "and draw | scan it plans [s] | planning / scanning |")
    print("|---|---|---|---|---|---|---|---|")
    sizes = [s for s in SIZES if len(sys.argv) < 3 or s[0] == int(sys.argv[2])]
    for n_tags, length, width in sizes:
        scene = evaluation_scenes(1, 61_000, n_tags, track_x=length, track_y=width)[0]
        settings = settings_for_scene(base, scene)
        speed = settings.track.speed_mm_min / 60_000.0  # [m/s]
        for draws in (1, DRAWS):
            session = Session(SimScanner(scene, settings, rng=np.random.default_rng(1)), settings,
                              targets=scene.epcs)
            planner = LookaheadPlanner(draws=draws)
            planner.attach(session)
            planner.reset(settings, rng=np.random.default_rng(2))
            session.begin()
            plan_s, scan_s, candidates, used = [], [], [], []
            for _ in range(steps):
                if session.done:
                    break
                state = session.state()
                candidates.append(len(planner.candidates(state)))
                start = time.process_time()
                setpoint = planner.next_setpoint(state)
                plan_s.append(time.process_time() - start)
                used.append(planner.last_draws)
                scan_s.append(float(np.hypot(*np.subtract(setpoint, state.antenna))) / speed)
                session.advance(setpoint)
            per = np.mean(plan_s) / (np.mean(candidates) * np.mean(used)) * 1000.0
            print(f"| {n_tags} | {length:g} x {width:g} | {draws} ({np.mean(used):.1f} used) | "
                  f"{np.mean(candidates):.1f} | "
                  f"{np.mean(plan_s):.2f} (max {max(plan_s):.2f}) | {per:.0f} | "
                  f"{np.mean(scan_s):.0f} | {max(p / s for p, s in zip(plan_s, scan_s, strict=True)):.3f} |")


if __name__ == "__main__":
    main()
