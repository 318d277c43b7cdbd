"""The evaluation's figures, each the counterpart of a thesis figure (PNG, matplotlib Agg)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

DPI = 120


def by_planner(data: dict[str, Any]) -> dict[str, list[dict[str, Any]]]:
    """Rounds grouped by planner, in the order the planners were given (variants last)."""
    out: dict[str, list[dict[str, Any]]] = {p: [] for p in data["planners"]}
    for r in data["results"]:
        out.setdefault(r["planner"], []).append(r)
    return out


def final_errors(rounds: list[dict[str, Any]]) -> np.ndarray:
    """Estimate minus truth of every tag of every round, shape (n, 3); unlocated tags dropped."""
    rows = np.array([e for r in rounds for e in r["errors"]], dtype=float).reshape(-1, 3)
    return rows[~np.isnan(rows).any(axis=1)]


def _cdf(ax, values, label, **kw):
    v = np.sort(np.asarray(values))
    if v.size:
        ax.plot(v, np.arange(1, v.size + 1) / v.size, label=label, **kw)


def _save(fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return path


def write_all(data: dict[str, Any], out: Path) -> list[Path]:
    """Write every figure the data supports into ``out``; returns their paths."""
    groups = by_planner(data)
    planners = [p for p in data["planners"] if groups.get(p)]
    written: list[Path] = []

    fig, axes = plt.subplots(1, 3, figsize=(11, 3.4), sharey=True)
    for ax, axis, name in zip(axes, range(3), "xyz", strict=True):
        for p in planners:
            _cdf(ax, np.abs(final_errors(groups[p])[:, axis]), p)
        ax.set_xlabel(f"|error in {name}| [m]")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("CDF")
    axes[0].legend()
    fig.suptitle("Fig. 6-1: absolute error per axis")
    written.append(_save(fig, out / "fig6-1_axis_error_cdf.png"))

    fig, ax = plt.subplots(figsize=(5.5, 3.8))
    for p in planners:
        _cdf(ax, np.linalg.norm(final_errors(groups[p]), axis=1), p)
    ax.set(xlabel="3D error [m]", ylabel="CDF", title="Fig. 6-2: 3D localization error")
    ax.grid(alpha=0.3)
    ax.legend()
    written.append(_save(fig, out / "fig6-2_3d_error_cdf.png"))

    fig, ax = plt.subplots(figsize=(6, 3.8))
    edges = np.arange(6.0, 62.0, 3.0)
    for p in planners:
        pts = np.array([c for r in groups[p] for c in r["curve"]], dtype=float).reshape(-1, 2)
        if not len(pts):
            continue
        idx = np.digitize(pts[:, 0], edges)
        centres, mean, lo, hi = [], [], [], []
        for b in np.unique(idx):
            v = pts[idx == b, 1]
            if v.size >= 3:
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
    written.append(_save(fig, out / "fig6-3_error_vs_distance.png"))

    for fname, title, values, ylabel in (
        ("fig6-4_error_per_planner.png", "Fig. 6-4: 3D error per planner",
         lambda rs: np.linalg.norm(final_errors(rs), axis=1), "3D error [m]"),
        ("fig6-5_distance_per_planner.png", "Fig. 6-5: total scanning distance per planner",
         lambda rs: np.array([r["total_distance_m"] for r in rs]), "distance [m]"),
    ):
        fig, ax = plt.subplots(figsize=(5, 3.6))
        vals = [values(groups[p]) for p in planners]
        means = [v.mean() for v in vals]
        err = np.array([[m - np.percentile(v, 10), np.percentile(v, 90) - m]
                        for m, v in zip(means, vals, strict=True)]).T
        ax.bar(planners, means, yerr=err, capsize=6, color="#4c72b0")
        ax.set(ylabel=ylabel, title=title)
        ax.grid(axis="y", alpha=0.3)
        written.append(_save(fig, out / fname))

    metrics = np.array([m for r in groups.get("random", []) for m in r["metrics"]],
                       dtype=float).reshape(-1, 5)
    if len(metrics):
        fig, axes = plt.subplots(1, 3, figsize=(12, 3.4))
        for ax, col, err_col, name, bins in (
            (axes[0], 0, 4, "DoP", np.array([0, 0.025, 0.05, 0.1, 0.2, 0.4, np.inf])),
            (axes[1], 1, 3, "c_x [m]", np.array([0, 0.05, 0.15, 0.25, 0.35, 0.6, np.inf])),
            (axes[2], 2, 4, "x aperture [m]", np.array([0, 0.5, 1.0, 1.5, 2.0, 2.5, np.inf])),
        ):
            idx = np.digitize(metrics[:, col], bins) - 1
            labels, med, lo, hi = [], [], [], []
            for b in range(len(bins) - 1):
                v = metrics[idx == b, err_col]
                if v.size < 5:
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
        written.append(_save(fig, out / "fig5-1_error_vs_confidence.png"))

    from rlsar.experiments.evaluate import NO_FILTER

    if groups.get("random") and groups.get(NO_FILTER):
        fig, ax = plt.subplots(figsize=(5.5, 3.8))
        _cdf(ax, np.linalg.norm(final_errors(groups["random"]), axis=1), "with interval filter")
        _cdf(ax, np.linalg.norm(final_errors(groups[NO_FILTER]), axis=1),
             "without interval filter", linestyle="--")
        ax.set(xlabel="3D error [m]", ylabel="CDF", title="Fig. 5-2: benefit of interval filtering")
        ax.grid(alpha=0.3)
        ax.legend()
        written.append(_save(fig, out / "fig5-2_interval_filter_cdf.png"))
    return written
