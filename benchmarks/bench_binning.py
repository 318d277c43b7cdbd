"""Coherent read binning (``[sar] bin_wavelengths``): localizer time and what it changes.

    python benchmarks/bench_binning.py

Localizes the thesis store log (tau_init then a serpentine, thesis and
realistic presets) with every bin size, in one run, and prints per size: the
localizer's wall time, its ratio to unbinned, the rows that reach the kernel,
the largest change of any tag's hologram relative to its peak, how many
estimates moved, and the mean 3D error.
"""

from __future__ import annotations

import time

import numpy as np

from rlsar.config import Settings
from rlsar.paths import tau_init
from rlsar.records import Move, ScanLog
from rlsar.sar import localizer as localizer_module
from rlsar.sar.localizer import Localizer
from rlsar.sim.scanner import SimScanner
from rlsar.sim.scene import settings_for_scene, store_scene

SERPENTINE = [Move(x, y) for x, y in [(0.1, 0.1), (2.9, 0.1), (2.9, 0.7), (0.1, 0.7), (0.1, 1.3),
                                     (2.9, 1.3), (2.9, 1.9), (0.1, 1.9)]]
BINS = (0.0, 1 / 64, 1 / 32, 1 / 16, 1 / 8)


def scans(settings: Settings) -> list[ScanLog]:
    scene = store_scene()
    sim = SimScanner(scene, settings_for_scene(settings, scene), rng=np.random.default_rng(0))
    return [sim.scan(tau_init(settings.track)), sim.scan(SERPENTINE)]


def main() -> None:
    scene = store_scene()
    truth = {t.epc: np.array([t.x, t.y, t.z]) for t in scene.tags}
    for preset, base in (("thesis", Settings()),
                         ("realistic", Settings().replace("sim", preset="realistic",
                                                          hopping=True, multipath=True)
                                                 .replace("sar", combine="channels"))):
        base = settings_for_scene(base, scene)
        logs = scans(base)
        reads = sum(len(log.reads) for log in logs)
        print(f"{preset} preset: {reads} reads in tau_init and a serpentine")
        print("  bin [lambda] | localizer [s] | speed-up | kernel rows | max |dP|/peak | "
              "estimates moved | mean error [m]")
        reference: dict[str, np.ndarray] = {}
        ref_pos: dict[str, tuple] = {}
        base_time = 0.0
        for b in BINS:
            settings = base.replace("sar", bin_wavelengths=b)
            rows = [0]
            kernel = localizer_module.bin_reads

            def counting(groups, bin_m, _kernel=kernel, _rows=rows):
                out = _kernel(groups, bin_m)
                _rows[0] += out.n_reads
                return out

            localizer_module.bin_reads = counting
            try:
                loc = Localizer(settings, scene.epcs)
                loc.update(logs[0])  # compile outside the timing
                loc = Localizer(settings, scene.epcs)
                rows[0] = 0
                t = time.perf_counter()
                for log in logs:
                    estimates = loc.update(log)
                dt = time.perf_counter() - t
            finally:
                localizer_module.bin_reads = kernel
            if b == 0:
                base_time = dt
                reference = {e: loc.hologram(e).copy() for e in scene.epcs}
                ref_pos = {e.epc: e.position for e in estimates}
            change = max(float(np.max(np.abs(loc.hologram(e) - reference[e])) / reference[e].max())
                         for e in scene.epcs)
            moved = sum(e.position != ref_pos[e.epc] for e in estimates)
            err = np.mean([np.linalg.norm(np.subtract(e.position, truth[e.epc]))
                           for e in estimates if e.position is not None])
            print(f"  1/{round(1 / b) if b else 'off':<5}     | {dt:13.3f} | {base_time / dt:7.1f}x | "
                  f"{rows[0]:11d} | {change:14.4f} | {moved:15d} | {err:.4f}")


if __name__ == "__main__":
    main()
