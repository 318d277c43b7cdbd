"""Wall time of `rlsar localize` on a 15-tag log of about 150,000 reads, and how cost grows.

    python benchmarks/bench_localize.py [side]

(``side``: only the whole command against numpy on two 5-tag logs, :func:`side_by_side`.)
The log is simulated (thesis store, tau_init then a serpentine), written to a
temporary folder and localized by the installed command, as a user would run
it. Then the localizer alone is timed for 15, 100 and 1,000 tags (1,000
reads each) on the thesis grid and on a 2 cm grid (fewer reads), with the
memory its per-tag state holds.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from rlsar.config import Settings
from rlsar.config.loading import load_settings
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


def _timed(cmd: list[str]) -> float:
    """Wall time of one whole command [s]; bytecode is written, as an installed package has it."""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    t = time.perf_counter()
    subprocess.run(cmd, check=True, capture_output=True, env=env)
    return time.perf_counter() - t


def _positions(path: Path) -> np.ndarray:
    return np.array([(t["x"], t["y"], t["z"]) for t in json.loads(path.read_text())["tags"]])


def side_by_side(runs: int = 5) -> None:
    """The whole command on two 5-tag logs, fast against numpy, alternated (medians of ``runs``).

    "numpy kernel" swaps only eq. 3.8's kernel (``[sar] kernel = "reference"``), so reads
    are binned as the fast path bins them; "plain numpy" also sums every read
    (``bin_wavelengths = 0``), eq. 3.8 as written, and runs once (a minute each).
    """
    scene = random_scene(5, rng=np.random.default_rng(3))
    thesis = Settings()
    sim = SimScanner(scene, thesis, rng=np.random.default_rng(0))
    realistic = load_settings("realistic")
    logs = {
        "thesis reader, tau_init + serpentine": ("thesis", ScanLog.concat(
            [sim.scan(tau_init(thesis.track)), sim.scan(SERPENTINE)])),
        "realistic (hopping) reader, tau_init": ("realistic", SimScanner(
            scene, realistic, rng=np.random.default_rng(0)).scan(tau_init(realistic.track))),
    }
    print("| log | reads | fast [s] | numpy kernel [s] | ratio | plain numpy [s] | ratio "
          "| fast vs plain: largest estimate change [m] |")
    print("|---|---|---|---|---|---|---|---|")
    for name, (config, log) in logs.items():
        with tempfile.TemporaryDirectory() as d:
            m, f = Path(d) / "measurements.csv", Path(d) / "feedback.csv"
            write_reads(log.reads, m)
            write_feedback(log.feedback, f)
            layers = {"fast": "", "kernel": 'kernel = "reference"\n',
                      "plain": 'kernel = "reference"\nbin_wavelengths = 0\n'}
            commands = {}
            for key, body in layers.items():
                toml = Path(d) / f"{key}.toml"
                toml.write_text(f'extends = "{config}"\n[sar]\n{body}')
                commands[key] = [sys.executable, "-m", "rlsar.cli", "localize", "-m", str(m), "-f",
                                 str(f), "--no-db", "--config", str(toml), "--json",
                                 str(Path(d) / f"{key}.json")]
            for key in ("fast", "kernel"):
                _timed(commands[key])  # warm the numba cache and the bytecode
            times: dict[str, list[float]] = {"fast": [], "kernel": []}
            for _ in range(runs):
                for key in times:
                    times[key].append(_timed(commands[key]))
            plain = _timed(commands["plain"])
            moved = np.abs(_positions(Path(d) / "fast.json") - _positions(Path(d) / "plain.json")).max()
        fast, kernel = (sorted(times[k])[runs // 2] for k in ("fast", "kernel"))
        print(f"| {name} | {len(log.reads):,} | {fast:.2f} | {kernel:.2f} | {kernel / fast:.1f}x "
              f"| {plain:.1f} | {plain / fast:.0f}x | {moved:.4f} |")


def main() -> None:
    if sys.argv[1:] == ["side"]:
        side_by_side()
        return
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
