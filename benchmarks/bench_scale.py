"""Store-sized tracks: peak memory and time per step for 15 to 5,000 tags on 3 to 10 m tracks.

    python benchmarks/bench_scale.py [STEPS] [TAGS,…] [TRACKS,…] [CONFIG]

Defaults: 3 planner steps after τ_init, tags 15,100,400,1000,5000, tracks 3x2,6x2,10x2,
the ``realistic`` preset, greedy, scene seed 7 (``evaluation_scenes``). Each case runs in a
process of its own, so that its peak resident memory (``ru_maxrss``) is its own. A step's
time is the whole loop's wall time for it (simulated reads, localization, planning); its
flight time is the path it flew at the track's speed, which is what a real rig spends on it.
"""

from __future__ import annotations

import json
import resource
import subprocess
import sys
import time


def case(n_tags: int, length: float, width: float, steps: int, config: str) -> dict:
    """One session, measured in this process."""
    from rlsar.config import load_settings
    from rlsar.experiments.episode import run_episode
    from rlsar.sim.scene import evaluation_scenes

    settings = load_settings(config)
    scene = evaluation_scenes(1, 7, n_tags, track_x=length, track_y=width)[0]
    rows = []
    last = [time.perf_counter()]

    def on_event(event) -> None:
        now = time.perf_counter()
        rows.append((event.step, now - last[0], event.step_distance_m))
        last[0] = now

    ep = run_episode(scene, settings, "greedy", 7, max_steps=steps, listeners=[on_event],
                     keep_events=False)
    speed_m_s = settings.track.speed_mm_min / 60_000.0
    reads = sum(e.reads for e in ep.result.estimates)
    return {"tags": n_tags, "track": f"{length:g} x {width:g}",
            "peak_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
            "wall_s": [round(r[1], 3) for r in rows],
            "flight_s": [round(r[2] / speed_m_s, 1) for r in rows],
            "converged": int(sum(e.converged for e in ep.result.estimates)),
            "reads_per_tag": reads / n_tags}


def main() -> None:
    if sys.argv[1:2] == ["--case"]:
        n, length, width, steps = int(sys.argv[2]), float(sys.argv[3]), float(sys.argv[4]), \
            int(sys.argv[5])
        print(json.dumps(case(n, length, width, steps, sys.argv[6])))
        return
    steps = int(sys.argv[1]) if len(sys.argv) > 1 else 3
    tags = [int(v) for v in (sys.argv[2] if len(sys.argv) > 2 else "15,100,400,1000,5000").split(",")]
    tracks = [tuple(float(x) for x in t.split("x"))
              for t in (sys.argv[3] if len(sys.argv) > 3 else "3x2,6x2,10x2").split(",")]
    config = sys.argv[4] if len(sys.argv) > 4 else "realistic"
    print(f"{config}, greedy, τ_init and {steps} steps, scene seed 7; step times are wall "
          f"time of the whole loop, one process per case\n")
    print("| track [m] | tags | peak [MiB] | reads per tag | converged | τ_init: time / flight [s] "
          "| a step: time / flight [s] (mean) | time ÷ flight |")
    print("|---|---|---|---|---|---|---|---|")
    for length, width in tracks:
        for n in tags:
            out = subprocess.run([sys.executable, __file__, "--case", str(n), str(length), str(width),
                                  str(steps), config], capture_output=True, text=True)
            if out.returncode != 0:
                tail = (out.stderr.strip().splitlines() or ["no output"])[-1]
                print(f"| {length:g} x {width:g} | {n} | failed: {tail} | | | | | |")
                continue
            r = json.loads(out.stdout.strip().splitlines()[-1])
            wall, flight = r["wall_s"], r["flight_s"]
            later_wall = sum(wall[1:]) / max(1, len(wall) - 1)
            later_flight = sum(flight[1:]) / max(1, len(flight) - 1)
            print(f"| {r['track']} | {n:,} | {r['peak_mib']:,.0f} | {r['reads_per_tag']:,.0f} "
                  f"| {r['converged']} | {wall[0]:.1f} / {flight[0]:.0f} "
                  f"| {later_wall:.2f} / {later_flight:.0f} | {sum(wall) / sum(flight):.4f} |",
                  flush=True)


if __name__ == "__main__":
    main()
