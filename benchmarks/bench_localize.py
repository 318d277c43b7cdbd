"""Wall time of `rlsar localize` on a 15-tag log of about 150,000 reads, and how cost grows.

    python benchmarks/bench_localize.py

The log is simulated (thesis store, tau_init then a serpentine), written to a
temporary folder and localized by the installed command, as a user would run
it. Then the localizer alone is timed for 15, 100 and 1,000 tags (1,000
reads each) on the thesis grid and on a 2 cm grid (fewer reads), with the
memory its per-tag state holds.
"""

from __future__ import annotations

import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from rlsar.config import Settings
from rlsar.paths import tau_init
from rlsar.records import Move, ScanLog, write_feedback, write_reads
from rlsar.sar.localizer import Localizer
from rlsar.sim.scanner import SimScanner
from rlsar.sim.scene import random_scene, store_scene

SERPENTINE = [Move(x, y) for x, y in [(0.1, 0.1), (2.9, 0.1), (2.9, 0.7), (0.1, 0.7), (0.1, 1.3),
                                     (2.9, 1.3), (2.9, 1.9), (0.1, 1.9)]]


def store_log() -> ScanLog:
    s = Settings().replace("sim", read_rate_hz=220.0)
    sim = SimScanner(store_scene(), s, rng=np.random.default_rng(0))
    return ScanLog.concat([sim.scan(tau_init(s.track)), sim.scan(SERPENTINE)])


def scaling(n_tags: int, reads_per_tag: int, settings: Settings) -> tuple[float, float, float]:
    scene = random_scene(n_tags, rng=np.random.default_rng(n_tags))
    rate = n_tags * reads_per_tag / 360.0 * 1.6  # about reads_per_tag kept per tag over tau_init
    s = settings.replace("sim", read_rate_hz=rate)
    log = SimScanner(scene, s, rng=np.random.default_rng(1)).scan(tau_init(s.track))
    loc = Localizer(s, scene.epcs)
    t = time.perf_counter()
    loc.update(log)
    dt = time.perf_counter() - t
    return dt, len(log.reads), loc.nbytes() / n_tags


def side_by_side(runs: int = 5) -> None:
    """The whole command on a 5-tag log: the fast kernel and the numpy reference, alternated."""
    s = Settings()
    scene = random_scene(5, rng=np.random.default_rng(3))
    sim = SimScanner(scene, s, rng=np.random.default_rng(0))
    log = ScanLog.concat([sim.scan(tau_init(s.track)), sim.scan(SERPENTINE)])
    with tempfile.TemporaryDirectory() as d:
        m, f, ref = Path(d) / "measurements.csv", Path(d) / "feedback.csv", Path(d) / "ref.toml"
        write_reads(log.reads, m)
        write_feedback(log.feedback, f)
        ref.write_text('extends = "thesis"\n[sar]\nkernel = "reference"\n')
        base = [sys.executable, "-m", "rlsar.cli", "localize", "-m", str(m), "-f", str(f), "--no-db",
                "--json", str(Path(d) / "out.json")]
        commands = {"fast": base, "reference": [*base, "--config", str(ref)]}
        times: dict[str, list[float]] = {k: [] for k in commands}
        for cmd in commands.values():
            subprocess.run(cmd, check=True, capture_output=True)  # warm the numba cache
        for _ in range(runs):
            for name, cmd in commands.items():
                t = time.perf_counter()
                subprocess.run(cmd, check=True, capture_output=True)
                times[name].append(time.perf_counter() - t)
    fast, ref_s = (sorted(times[k])[runs // 2] for k in ("fast", "reference"))
    print(f"rlsar localize, 5 tags, {len(log.reads)} reads, whole command, median of {runs} "
          f"alternated: fast kernel {fast:.2f} s, numpy reference {ref_s:.2f} s: {ref_s / fast:.1f}x")


def main() -> None:
    log = store_log()
    with tempfile.TemporaryDirectory() as d:
        m, f = Path(d) / "measurements.csv", Path(d) / "feedback.csv"
        write_reads(log.reads, m)
        write_feedback(log.feedback, f)
        cmd = [sys.executable, "-m", "rlsar.cli", "localize", "-m", str(m), "-f", str(f),
               "--json", str(Path(d) / "out.json")]
        subprocess.run(cmd, check=True, capture_output=True)  # warm the numba cache
        t = time.perf_counter()
        subprocess.run(cmd, check=True, capture_output=True)
        wall = time.perf_counter() - t
    print(f"rlsar localize, 15 tags, {len(log.reads)} reads: {wall:.2f} s wall (whole command)")
    print()
    side_by_side()
    print()
    print("| grid | tags | reads | localize [s] | per tag [ms] | state per tag [KiB] |")
    print("|---|---|---|---|---|---|")
    thesis = Settings()
    fine = Settings().replace("grid", dx=0.02, dy=0.02, dz=0.02)
    for name, s, rows in (("thesis", thesis, ((15, 1000), (100, 1000), (1000, 1000))),
                          ("2 cm", fine, ((15, 100), (100, 100)))):
        for n_tags, per_tag in rows:
            dt, n_reads, mem = scaling(n_tags, per_tag, s)
            print(f"| {name} | {n_tags} | {n_reads} | {dt:.2f} | {1000 * dt / n_tags:.1f} "
                  f"| {mem / 1024:.0f} |")


if __name__ == "__main__":
    main()
