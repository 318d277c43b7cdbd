"""A simulated twin of AdaRF's test recordings: does the simulator err as the real reads do?

    python tools/adarf_twin.py OUT [SIM] [CONFIG]

OUT is the folder ``tools/adarf.py site`` wrote (OUT/adarf.toml and the recordings under
OUT/D*/test/). For each test recording the simulator flies the recording's own path (its
feedback rows as knots) over its surveyed tags, hopping over the recording's own channels
at its read rate; the real and the simulated log are localized with the same configuration
(CONFIG, default OUT/adarf.toml), and per dataset the 2D errors (x and depth) are printed
side by side: mean, p90 and the mean depth error. SIM overrides simulator settings
(``key=value,…``), e.g. ``floor_reflection=0.4``.
"""

from __future__ import annotations

import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from rlsar.config import load_settings
from rlsar.records import ScanLog, read_recording, read_scene
from rlsar.sar.localizer import Localizer
from rlsar.sim.scanner import SimScanner


def _errors(settings, log: ScanLog, truth: dict[str, np.ndarray]) -> list[tuple[float, float]]:
    """(2D error, signed depth error) [m] of each located tag."""
    out = []
    for e in Localizer(settings, sorted(truth)).update(log):
        if e.position is not None:
            d = np.subtract(e.position, truth[e.epc])
            out.append((float(np.hypot(d[0], d[2])), float(d[2])))
    return out


def twin(args: tuple[str, str, dict[str, float], int]) -> tuple[list, list]:
    """Real and simulated errors of one recording."""
    folder, config, sim, seed = args
    settings = load_settings(config)
    log, _ = read_recording(Path(folder))
    scene = read_scene(Path(folder) / "scene.json")
    truth = {t.epc: np.array([t.x, t.y, t.z]) for t in scene.tags}
    fb = log.feedback
    duration = float(fb.t[-1] - fb.t[0])
    channels = tuple(float(f) / 1e3 for f in np.unique(log.reads.frequency_hz))
    settings = settings.replace("sim", read_rate_hz=len(log.reads) / duration,
                                channels_khz=channels, **sim)
    scanner = SimScanner(scene, settings, rng=np.random.default_rng(seed),
                         start=(float(fb.x[0]), float(fb.y[0])))
    reads = scanner.reads_on_path(fb.t, np.column_stack([fb.x, fb.y]))
    return _errors(settings, log, truth), _errors(settings, ScanLog(fb, reads), truth)


def _line(name: str, errors: np.ndarray) -> str:
    return (f"{name} {errors[:, 0].mean():.3f} / {np.quantile(errors[:, 0], 0.9):.3f}, "
            f"depth {errors[:, 1].mean():+.3f}")


def main() -> None:
    out = Path(sys.argv[1])
    sim = {}
    if len(sys.argv) > 2 and sys.argv[2]:
        sim = {k: float(v) for k, v in (kv.split("=") for kv in sys.argv[2].split(","))}
    config = sys.argv[3] if len(sys.argv) > 3 else str(out / "adarf.toml")
    print("| dataset | recordings | tags | real: mean / p90 [m], mean depth error | "
          "simulated | simulated / real, mean and p90 |")
    print("|---|---|---|---|---|---|")
    for dataset in sorted(out.glob("D*/test")):
        folders = sorted(str(p) for p in dataset.glob("*/") if (p / "scene.json").exists())
        with ProcessPoolExecutor(2) as pool:
            pairs = list(pool.map(twin, [(f, config, sim, i) for i, f in enumerate(folders)]))
        real = np.array([e for r, _ in pairs for e in r])
        simulated = np.array([e for _, s in pairs for e in s])
        ratio = (simulated[:, 0].mean() / real[:, 0].mean(),
                 np.quantile(simulated[:, 0], 0.9) / np.quantile(real[:, 0], 0.9))
        print(f"| {dataset.parent.name} | {len(folders)} | {len(real)} | {_line('', real)} | "
              f"{_line('', simulated)} | {ratio[0]:.2f} / {ratio[1]:.2f} |", flush=True)


if __name__ == "__main__":
    main()
