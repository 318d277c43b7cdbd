"""The evaluation's figures, one function per thesis figure (PNG; matplotlib Figures, no pyplot)."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from rlsar.experiments.results import (
    NO_FILTER,
    Evaluation,
    RoundResult,
    calibration_curve,
    final_errors,
)

DPI = 120
DISTANCE_BIN_START_M = 6.0  # [m] τ_init's length: no scan ends before it (Fig. 6-3 bins)
DISTANCE_BIN_STOP_M = 62.0  # [m]
DISTANCE_BIN_WIDTH_M = 3.0  # [m]
MIN_ROUNDS_PER_BIN = 3  # a distance bin with fewer points is not drawn
MIN_TAGS_PER_BAR = 5  # a confidence bin with fewer tags is not drawn (Fig. 5-1)
DOP_BINS = (0, 0.025, 0.05, 0.1, 0.2, 0.4, np.inf)  # Fig. 5-1
CX_BINS_M = (0, 0.05, 0.15, 0.25, 0.35, 0.6, np.inf)  # [m]
APERTURE_BINS_M = (0, 0.5, 1.0, 1.5, 2.0, 2.5, np.inf)  # [m]

Groups = dict[str, list[RoundResult]]


def _cdf(ax, values, label, **kw) -> None:
    v = np.sort(np.asarray(values))
    if v.size:
        ax.plot(v, np.arange(1, v.size + 1) / v.size, label=label, **kw)


def _save(fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    return path


def _norms(rounds: Sequence[RoundResult]) -> np.ndarray:
    return np.linalg.norm(final_errors(rounds), axis=1)


def axis_error_cdf(groups: Groups, planners: Sequence[str], out: Path) -> Path:
    """Fig. 6-1: CDF of the absolute error along x, y and z, per planner."""
    fig = Figure(figsize=(11, 3.4))
    axes = fig.subplots(1, 3, sharey=True)
    for ax, axis, name in zip(axes, range(3), "xyz", strict=True):
        for p in planners:
            _cdf(ax, np.abs(final_errors(groups[p])[:, axis]), p)
        ax.set_xlabel(f"|error in {name}| [m]")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("CDF")
    axes[0].legend()
    fig.suptitle("Fig. 6-1: absolute error per axis")
    return _save(fig, out / "fig6-1_axis_error_cdf.png")


def error_cdf(groups: Groups, planners: Sequence[str], out: Path) -> Path:
    """Fig. 6-2: CDF of the 3D error, per planner."""
    fig = Figure(figsize=(5.5, 3.8))
    ax = fig.subplots()
    for p in planners:
        _cdf(ax, _norms(groups[p]), p)
    ax.set(xlabel="3D error [m]", ylabel="CDF", title="Fig. 6-2: 3D localization error")
    ax.grid(alpha=0.3)
    ax.legend()
    return _save(fig, out / "fig6-2_3d_error_cdf.png")


def error_against_distance(groups: Groups, planners: Sequence[str], out: Path) -> Path:
    """Fig. 6-3: mean 3D error against the distance flown, with a 10th–90th percentile band."""
    fig = Figure(figsize=(6, 3.8))
    ax = fig.subplots()
    edges = np.arange(DISTANCE_BIN_START_M, DISTANCE_BIN_STOP_M, DISTANCE_BIN_WIDTH_M)
    for p in planners:
        pts = np.array([c for r in groups[p] for c in r.curve], dtype=float).reshape(-1, 2)
        if not len(pts):
            continue
        idx = np.digitize(pts[:, 0], edges)
        centres, mean, lo, hi = [], [], [], []
        for b in np.unique(idx):
            v = pts[idx == b, 1]
            if v.size >= MIN_ROUNDS_PER_BIN:
                centres.append(pts[idx == b, 0].mean())
                mean.append(v.mean())
                lo.append(np.percentile(v, 10))
                hi.append(np.percentile(v, 90))
        line = ax.plot(centres, mean, marker="o", ms=3, label=p)[0]
        ax.fill_between(centres, lo, hi, color=line.get_color(), alpha=0.15)
    ax.set(xlabel="total scanning distance [m]", ylabel="mean 3D error [m]",
           title="Fig. 6-3: error against distance (10th-90th percentile band)")
    ax.grid(alpha=0.3)
    ax.legend()
    return _save(fig, out / "fig6-3_error_vs_distance.png")


def _bars(groups: Groups, planners: Sequence[str], values: Callable[[list[RoundResult]], np.ndarray],
          ylabel: str, title: str, path: Path) -> Path:
    """Mean per planner with 10th–90th percentile whiskers (never below zero length)."""
    fig = Figure(figsize=(5, 3.6))
    ax = fig.subplots()
    vals = [values(groups[p]) for p in planners]
    means = [float(v.mean()) if v.size else 0.0 for v in vals]
    err = np.array([[m - np.percentile(v, 10), np.percentile(v, 90) - m] if v.size else [0.0, 0.0]
                    for m, v in zip(means, vals, strict=True)]).reshape(-1, 2).T
    ax.bar(planners, means, yerr=np.maximum(err, 0.0), capsize=6, color="#4c72b0")
    ax.set(ylabel=ylabel, title=title)
    ax.grid(axis="y", alpha=0.3)
    return _save(fig, path)


def error_per_planner(groups: Groups, planners: Sequence[str], out: Path) -> Path:
    """Fig. 6-4: mean 3D error per planner."""
    return _bars(groups, planners, _norms, "3D error [m]", "Fig. 6-4: 3D error per planner",
                 out / "fig6-4_error_per_planner.png")


def distance_per_planner(groups: Groups, planners: Sequence[str], out: Path) -> Path:
    """Fig. 6-5: mean total scanning distance per planner."""
    return _bars(groups, planners, lambda rs: np.array([r.total_distance_m for r in rs]),
                 "distance [m]", "Fig. 6-5: total scanning distance per planner",
                 out / "fig6-5_distance_per_planner.png")


def error_against_confidence(rounds: Sequence[RoundResult], out: Path) -> Path | None:
    """Fig. 5-1: median error against DoP, c_x and the x aperture (the random planner's tags)."""
    metrics = np.array([m for r in rounds for m in r.metrics], dtype=float).reshape(-1, 5)
    if not len(metrics):
        return None
    fig = Figure(figsize=(12, 3.4))
    axes = fig.subplots(1, 3)
    for ax, col, err_col, name, bins in (
        (axes[0], 0, 4, "DoP", np.array(DOP_BINS)),
        (axes[1], 1, 3, "c_x [m]", np.array(CX_BINS_M)),
        (axes[2], 2, 4, "x aperture [m]", np.array(APERTURE_BINS_M)),
    ):
        idx = np.digitize(metrics[:, col], bins) - 1
        labels, med, lo, hi = [], [], [], []
        for b in range(len(bins) - 1):
            v = metrics[idx == b, err_col]
            if v.size < MIN_TAGS_PER_BAR:
                continue
            labels.append(f"<{bins[b + 1]:g}" if np.isfinite(bins[b + 1]) else f">{bins[b]:g}")
            m = np.median(v)
            med.append(m)
            lo.append(m - np.percentile(v, 10))
            hi.append(np.percentile(v, 90) - m)
        ax.bar(labels, med, yerr=[lo, hi], capsize=4, color="#55a868")
        ax.set(xlabel=name, ylabel=("3D" if err_col == 4 else "x") + " error [m]")
        ax.grid(axis="y", alpha=0.3)
    fig.suptitle("Fig. 5-1: median error against confidence metrics (random planner)")
    return _save(fig, out / "fig5-1_error_vs_confidence.png")


def interval_filter_cdf(with_filter: Sequence[RoundResult], without: Sequence[RoundResult],
                        out: Path) -> Path:
    """Fig. 5-2: 3D error CDF of the random planner with and without the maximum-gap filter."""
    fig = Figure(figsize=(5.5, 3.8))
    ax = fig.subplots()
    _cdf(ax, _norms(with_filter), "with interval filter")
    _cdf(ax, _norms(without), "without interval filter", linestyle="--")
    ax.set(xlabel="3D error [m]", ylabel="CDF", title="Fig. 5-2: benefit of interval filtering")
    ax.grid(alpha=0.3)
    ax.legend()
    return _save(fig, out / "fig5-2_interval_filter_cdf.png")


def region_calibration(groups: Groups, planners: Sequence[str], region_level: float,
                       out: Path) -> Path | None:
    """Nominal against measured coverage of the reported region, per planner (every step)."""
    curves = {p: calibration_curve(groups[p], region_level) for p in planners}
    if not any(curves.values()):
        return None
    fig = Figure(figsize=(4.8, 4.2))
    ax = fig.subplots()
    ax.plot([0.5, 1.0], [0.5, 1.0], color="0.6", lw=1, ls="--", label="calibrated")
    for p, curve in curves.items():
        if curve:
            nominal, measured = zip(*curve, strict=True)
            ax.plot(nominal, measured, marker="o", ms=3, label=p)
    ax.axvline(region_level, color="0.8", lw=1)
    ax.set(xlabel="nominal coverage", ylabel="measured coverage", xlim=(0.48, 1.0),
           ylim=(0.0, 1.02), title="Does the region hold the tag?")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return _save(fig, out / "region_calibration.png")


def write_all(data: Evaluation, out: Path) -> list[Path]:
    """Write every figure the data supports into ``out``; returns their paths."""
    groups = data.by_planner()
    planners = [p for p in data.planners if groups.get(p)]
    written = [figure(groups, planners, out) for figure in (
        axis_error_cdf, error_cdf, error_against_distance, error_per_planner,
        distance_per_planner)]
    confidence = error_against_confidence(groups.get("random", []), out)
    if confidence is not None:
        written.append(confidence)
    if groups.get("random") and groups.get(NO_FILTER):
        written.append(interval_filter_cdf(groups["random"], groups[NO_FILTER], out))
    calibration = region_calibration(groups, planners, data.region_level, out)
    if calibration is not None:
        written.append(calibration)
    return written
