"""Real reads of a moving antenna: rlsar beside its peers, on the public AdaRF data.

    git clone https://github.com/dapowan/AdaRF      # the data and its authors' code
    pip install scipy                                # their code needs it; rlsar does not
    python tools/adarf.py ADARF_DIR [DATASETS] [WORKERS]
    python tools/adarf.py site ADARF_DIR OUT [DATASETS] [WORKERS] [VOXEL_M]   # tools/adarf_site.py

AdaRF's test sets (default datasets 2, 3, 4 and 5) hold real Impinj reads of
tags in a vertical plane in front of an antenna that stops at 50 points 2 cm
apart along x, on 8 channels (920.625–924.125 MHz); the tags' positions come
from the repository's ``dataset/config.txt`` through its own ``create_truth``.
The peers are the AdaRF authors' implementations, imported from
``ADARF_DIR/codes`` and run as they are on a 100 × 100 grid of 1 cm: Tagoram's
differential augmented hologram, MobiTagbot (one coherent sum over all
channels, each aperture point weighted by the entropy of its phase steps
across channels), RF-Scanner (a hyperbola fitted per channel) and STPP (its
V-zone gives x only). They take one phase per channel and point: the
circular mean of that point's reads, unwrapped along x, at the points every
channel read (their ``preprocess``). rlsar takes every read as it came, the
antenna at each stop for the stop's reads, through the whole pipeline of
thesis §3.2 (``Localizer``), on a 1 cm grid over the same plane: the plane is
rlsar's x–z plane, the antenna 1 m above it (rlsar's z = 1 m − AdaRF's y).
Prints, per dataset and method, the 2D error's mean, median and p90 and the x
error's mean and median [m] (STPP: x only).
"""

from __future__ import annotations

import csv
import math
import sys
import warnings
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from rlsar.config import Settings
from rlsar.records import Feedback, Reads, ScanLog
from rlsar.sar.localizer import Localizer

ANTENNA_Z = 1.0  # [m] rlsar's antenna height over the tags' plane: depth = 1 m − z
STOP_S = 1.0  # [s] the time given to each stop's reads in the log built for rlsar

# rlsar's configurations on these data: (name, [sar] and [radio] overrides)
_CANDIDATES = {"refine": True, "refine_candidates": 4}
RLSAR = {
    "rlsar clusters (thesis)": {"sar": {}},
    "rlsar channels": {"sar": {"combine": "channels", **_CANDIDATES}},
    "rlsar coherent": {"sar": {"combine": "coherent", **_CANDIDATES}},
    "rlsar channels, π-folded": {"sar": {"combine": "channels", **_CANDIDATES},
                                 "radio": {"phase_range": "pi"}},
    "rlsar coherent, π-folded": {"sar": {"combine": "coherent", **_CANDIDATES},
                                 "radio": {"phase_range": "pi"}},
}


def rlsar_settings(overrides: dict) -> Settings:
    """The AdaRF plane as an rlsar world: antenna line along x at y = 0, z = 1 m; tags below it."""
    s = Settings()
    s = s.replace("region", x=(0.0, 1.0), y=(0.0, 0.01), z=(0.0, 0.65))
    s = s.replace("track", x=(0.0, 1.0), y=(0.0, 0.01), antenna_z=ANTENNA_Z)
    s = s.replace("grid", dx=0.01, dy=0.01, dz=0.01)
    s = s.replace("radio", **{"phase_range": "2pi", **overrides.get("radio", {})})
    return s.replace("sar", **overrides.get("sar", {}))


def read_experiment(folder: Path) -> dict[str, np.ndarray]:
    """Every read of one experiment: epc, frequency [Hz], phase [rad], aperture index and x [m]."""
    cols: dict[str, list] = {"epc": [], "frequency": [], "phase": [], "point": [], "x": []}
    for point in range(50):
        with open(folder / f"{point}.csv", encoding="utf-8-sig", newline="") as f:
            for row in csv.DictReader(f):
                cols["epc"].append(row["epc"])
                cols["frequency"].append(float(row["frequency"]))
                cols["phase"].append(float(row["phase"]))
                cols["point"].append(point)
                cols["x"].append(float(row["x"]))
    return {k: np.asarray(v) for k, v in cols.items()}


def experiment_log(data: dict[str, np.ndarray]) -> ScanLog:
    """One experiment as rlsar's two tables: each stop's reads inside its second, at the stop."""
    n = data["epc"].size
    order = np.lexsort((np.arange(n), data["point"]))
    point = data["point"][order]
    spread = (np.arange(n) - np.searchsorted(point, point)) / max(1, np.bincount(point).max())
    t = point * STOP_S + 0.1 + 0.8 * spread  # each stop's reads inside its second
    stops = np.unique(point)
    x_at = {p: float(data["x"][data["point"] == p][0]) for p in stops}
    ft = np.concatenate([[p * STOP_S, p * STOP_S + 0.95] for p in stops])
    fx = np.concatenate([[x_at[p], x_at[p]] for p in stops])
    return ScanLog(Feedback.from_columns(ft, fx, np.zeros_like(fx)),
                   Reads.from_columns(t, data["epc"][order], np.full(n, -50.0),
                                      np.mod(data["phase"][order], 2 * math.pi),  # 2π itself: 0
                                      data["frequency"][order]))


def rlsar_estimates(data: dict[str, np.ndarray], epcs: list[str], overrides: dict) -> dict:
    """rlsar's (x, depth) per tag [m] from the experiment's reads."""
    out = {}
    for e in Localizer(rlsar_settings(overrides), epcs).update(experiment_log(data)):
        if e.position is not None:
            out[e.epc] = (e.position[0], ANTENNA_Z - e.position[2])
    return out


def peer_inputs(data: dict[str, np.ndarray], epc: str, fres: list[int]):
    """The peers' (phases, xs) of one tag: F × P, circular means, unwrapped, complete points only."""
    mine = data["epc"] == epc
    phases = np.full((len(fres), 50), np.nan)
    xs = np.zeros((len(fres), 50))
    for f, fre in enumerate(fres):
        sel = mine & (data["frequency"] == fre)
        for p in np.unique(data["point"][sel]):
            at = sel & (data["point"] == p)
            phases[f, p] = np.angle(np.mean(np.exp(1j * data["phase"][at]))) % (2 * math.pi)
    for p in range(50):
        xs[:, p] = data["x"][data["point"] == p][0] if np.any(data["point"] == p) else np.nan
    keep = ~np.isnan(phases).any(axis=0) & ~np.isnan(xs[0])
    return np.unwrap(phases[:, keep], axis=1), xs[:, keep]


def peer_estimates(codes: Path, data, epcs, fres) -> dict[str, dict]:
    """Each peer's (x, depth) per tag [m]; STPP's depth is None (it gives x only)."""
    sys.path.insert(0, str(codes.parent))
    if not hasattr(np, "int"):  # their STPP uses numpy's old alias of int, gone since numpy 1.24
        np.int = int  # type: ignore[attr-defined]
    from codes.hologram import Hologram
    from codes.other_schemes import rf_scanner, stpp

    out: dict[str, dict] = {"Tagoram DAH": {}, "MobiTagbot": {}, "RF-Scanner": {}, "STPP": {}}
    for epc in epcs:
        phases, xs = peer_inputs(data, epc, fres)
        if phases.shape[1] < 5:
            continue
        holo = Hologram([100, 100, 0.01, 0.01], phases, xs, np.asarray(fres, dtype=float))
        for name, image in (("Tagoram DAH", holo.holo_tagoram()), ("MobiTagbot", holo.holo_mobitagbot())):
            row, col = np.unravel_index(int(np.argmax(image)), image.shape)
            out[name][epc] = ((col + 1) * 0.01, (100 - row) * 0.01)  # their map's rows run down y
        try:
            out["RF-Scanner"][epc] = tuple(float(v) for v in rf_scanner(phases, xs, fres))
        except RuntimeError:  # curve_fit found no fit
            pass
        out["STPP"][epc] = (float(stpp(phases, xs, fres)), None)
    return out


def one_experiment(args):
    root, dataset, folder, truth_by_epc = args
    warnings.simplefilter("ignore")  # the peers' polyfit and curve_fit warn on bad fits
    data = read_experiment(folder)
    data["epc"] = np.char.lower(data["epc"].astype(str))
    epcs = sorted(truth_by_epc)
    sys.path.insert(0, str(root))
    from codes.config import FRE_TEST

    results = {name: rlsar_estimates(data, epcs, ov) for name, ov in RLSAR.items()}
    results.update(peer_estimates(root / "codes", data, epcs, list(FRE_TEST)))
    errors: dict[str, list[tuple[float, float]]] = {}
    for name, est in results.items():
        for epc, truth in truth_by_epc.items():
            if epc not in est:
                continue
            x, depth = est[epc]
            err = math.nan if depth is None else math.hypot(x - truth[0], depth - truth[1])
            errors.setdefault(name, []).append((err, abs(x - truth[0])))
    return dataset, errors


def experiments(root: Path, datasets: list[int], split: str = "test"):
    """(root, dataset, folder, {epc: (x, depth)}) of every experiment of a split, truth by AdaRF's code."""
    sys.path.insert(0, str(root))
    import codes.config as cfg
    from codes.reconstruct_tag_location import create_truth

    lines = (root / "dataset" / "config.txt").read_text().splitlines()[1:]
    separation = {}
    for line in lines:  # the optional sixth item is the experiment's own tag separation
        items = line.split()
        if len(items) > 5:
            first, last = (int(v) for v in items[1].split(":")[0].split("-"))
            for j in range(first, last + 1):
                separation[f"19{items[0]}-{j:02d}-{items[3]}-{items[4]}"] = float(items[5])
    jobs = []
    for d in datasets:
        conf = getattr(cfg, f"CONFIG_D{d}_{split.upper()}")
        centres = __import__("codes.reconstruct_tag_location", fromlist=["read_config"]).read_config(
            str(root / "dataset" / "config.txt"), conf["year"])
        epcs = [e.decode().lower() for e in conf["EPC"]]
        for folder in sorted((root / "dataset" / str(d) / split).iterdir()):
            x_c, y = centres[folder.name]
            truth = create_truth(x_c, y, len(epcs), separation.get(folder.name, conf["separation"]),
                                 conf.get("line"), conf.get("line_spacing"))
            jobs.append((root, d, folder, {e: tuple(p) for e, p in zip(epcs, truth, strict=True)}))
    return jobs


def main() -> None:
    if sys.argv[1] == "site":
        from adarf_site import main as site_main  # beside this file

        return site_main(sys.argv[2:])
    root = Path(sys.argv[1]).resolve()
    datasets = [int(v) for v in (sys.argv[2] if len(sys.argv) > 2 else "2,3,4,5").split(",")]
    workers = int(sys.argv[3]) if len(sys.argv) > 3 else 2
    with ProcessPoolExecutor(workers) as pool:
        done = list(pool.map(one_experiment, experiments(root, datasets)))
    for d in datasets:
        merged: dict[str, list[tuple[float, float]]] = {}
        for dataset, errors in done:
            if dataset == d:
                for name, e in errors.items():
                    merged.setdefault(name, []).extend(e)
        print(f"\ndataset {d} ({sum(1 for ds, _ in done if ds == d)} experiments)\n")
        print("| method | tags | 2D error: mean [m] | median [m] | p90 [m] | x error: mean [m] | "
              "median [m] |")
        print("|---|---|---|---|---|---|---|")
        for name, e in merged.items():
            a, ax = np.asarray(e).T
            both = "– | – | –" if np.isnan(a).all() else (
                f"{a.mean():.3f} | {np.median(a):.3f} | {np.quantile(a, 0.9):.3f}")
            print(f"| {name} | {a.size} | {both} | {ax.mean():.3f} | {np.median(ax):.3f} |")


if __name__ == "__main__":
    main()
