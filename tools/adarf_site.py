"""Real reads, side by side: rlsar with no site fit and site-calibrated, on AdaRF's D2–D5.

    python tools/adarf.py site ADARF_DIR OUT [DATASETS] [WORKERS] [VOXEL_M]

For each dataset, its training and test experiments are written as rlsar recordings under OUT
(measurements.csv, feedback.csv and a scene.json of the tags' surveyed positions: the data
stay out of the repository), with OUT/adarf.toml, the AdaRF plane over ``extends =
"realistic"`` (tools/adarf.py). ``rlsar calibrate site`` then fits OUT/D{d}/site.toml on the
training recordings (other tags, one channel, at known positions: what a store's reference
tags would be), and every test recording is localized with each layer. Prints, per dataset,
the region's coverage and the (x, depth) error's mean, median and p90 [m]. VOXEL_M is the
coarse voxel along x and depth (default 0.01 m; the realistic preset's own is 0.1 m).
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from adarf import ANTENNA_Z, experiment_log, experiments, read_experiment

from rlsar.config import load_settings
from rlsar.records import write_feedback, write_reads
from rlsar.sar.localizer import Localizer

GEOMETRY = """# The AdaRF plane (tools/adarf.py): the antenna line along x at y = 0, 1 m above the tags' plane
extends = "realistic"

[track]
x = [0.0, 1.0]
y = [0.0, 0.01]
antenna_z = 1.0

[region]
x = [0.0, 1.0]
y = [0.0, 0.01]
z = [0.0, 0.65]

[grid]
dx = 0.01
dy = 0.01
dz = 0.01

[radio]
phase_range = "2pi"
"""


def write_recording(job, out: Path) -> Path:
    _, _, folder, truth = job
    target = out / folder.name
    target.mkdir(parents=True, exist_ok=True)
    data = read_experiment(folder)
    data["epc"] = np.char.lower(data["epc"].astype(str))
    log = experiment_log(data)
    write_reads(log.reads, target / "measurements.csv")
    write_feedback(log.feedback, target / "feedback.csv")
    tags = [{"epc": e, "x": float(x), "y": 0.005, "z": float(ANTENNA_Z - depth)}
            for e, (x, depth) in truth.items()]
    (target / "scene.json").write_text(json.dumps({"tags": tags}))
    return target


def judge(args) -> list[tuple[float, bool, float, float]]:
    """(2D error, region held, region x and depth sizes) of every tag of one test recording."""
    folder, config = args
    from rlsar.records import read_recording, read_scene

    settings = load_settings(config)
    log, _ = read_recording(folder)
    truth = {t.epc: (t.x, t.y, t.z) for t in read_scene(folder / "scene.json").tags}
    out = []
    for e in Localizer(settings, sorted(truth)).update(log):
        if e.position is None:
            continue
        err = np.subtract(e.position, truth[e.epc])
        inside = bool(np.all(np.abs(err) <= np.asarray(e.region) / 2 + 1e-12))
        out.append((math.hypot(err[0], err[2]), inside, e.region[0], e.region[2]))
    return out


def main(argv: list[str]) -> None:
    root, out = Path(argv[0]).resolve(), Path(argv[1]).resolve()
    datasets = [int(v) for v in (argv[2] if len(argv) > 2 else "2,3,4,5").split(",")]
    workers = int(argv[3]) if len(argv) > 3 else 2
    voxel = float(argv[4]) if len(argv) > 4 else 0.01
    out.mkdir(parents=True, exist_ok=True)
    (out / "adarf.toml").write_text(GEOMETRY.replace("dx = 0.01", f"dx = {voxel:g}")
                                    .replace("dz = 0.01", f"dz = {voxel:g}"))
    print("| dataset | configuration | test tags | region holds | region x × depth, median [cm] | "
          "mean [m] | median [m] | p90 [m] |")
    print("|---|---|---|---|---|---|---|---|")
    for d in datasets:
        folders = {"test": [write_recording(job, out / f"D{d}" / "test")
                            for job in experiments(root, [d], "test")]}
        configs = [("realistic, no site fit", out / "adarf.toml")]
        try:  # D5's training configuration lists 11 tags for 10 positions: no truth to fit on
            folders["train"] = [write_recording(job, out / f"D{d}" / "train")
                                for job in experiments(root, [d], "train")]
        except ValueError as exc:
            print(f"D{d}: no site fit, its training truth cannot be built ({exc})", file=sys.stderr)
            folders["train"] = []
        site = out / f"D{d}" / "site.toml"
        args = [sys.executable, "-m", "rlsar.cli", "calibrate", "site", "--config",
                str(out / "adarf.toml"), "--out", str(site)]
        for f in folders["train"]:
            args += ["--recording", str(f)]
        if folders["train"]:
            fitted = subprocess.run(args, capture_output=True, text=True)
            print(fitted.stderr, file=sys.stderr)
            if fitted.returncode == 0:
                configs.append(("realistic + calibrate site", site))
        for label, config in configs:
            with ProcessPoolExecutor(workers) as pool:
                rows = [r for part in pool.map(judge, [(f, str(config)) for f in folders["test"]])
                        for r in part]
            err = np.array([r[0] for r in rows])
            held = np.mean([r[1] for r in rows])
            size = np.median([r[2] for r in rows]) * 100, np.median([r[3] for r in rows]) * 100
            print(f"| D{d} | {label} | {len(rows)} | {held:.1%} | {size[0]:.0f} × {size[1]:.0f} | "
                  f"{err.mean():.3f} | "
                  f"{np.median(err):.3f} | {np.quantile(err, 0.9):.3f} |", flush=True)
