"""A top-down map of a session as a PNG: track, path flown, estimates with their intervals, truth."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import matplotlib.patches as mpatches
import numpy as np
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from rlsar.config import Settings
from rlsar.records import Scene
from rlsar.sar.localizer import TagEstimate


def draw_map(
    path: str | Path,
    settings: Settings,
    estimates: Sequence[TagEstimate],
    flown: np.ndarray,
    scene: Scene | None = None,
    title: str = "rlsar session",
) -> Path:
    """Write the map; each estimate is drawn with its region's (c_x, c_y) box (eq. 3.13)."""
    fig = Figure(figsize=(7, 5))  # no pyplot: no global backend, nothing to close
    ax = fig.subplots()
    (x0, x1), (y0, y1) = settings.track.x, settings.track.y
    ax.add_patch(mpatches.Rectangle((x0, y0), x1 - x0, y1 - y0, fill=False, lw=1.5, ec="0.3",
                                    label="track"))
    if scene is not None:
        for box in scene.furniture:
            (fx0, fx1), (fy0, fy1) = box.x, box.y
            ax.add_patch(mpatches.Rectangle((fx0, fy0), fx1 - fx0, fy1 - fy0, color="0.88",
                                            zorder=0))
            ax.text((fx0 + fx1) / 2, (fy0 + fy1) / 2, box.kind, ha="center",
                    va="center", fontsize=7, color="0.5")
    if len(flown):
        ax.plot(flown[:, 0], flown[:, 1], color="#4c72b0", lw=1, alpha=0.8, label="antenna path")
    truth = {t.epc: t for t in scene.tags} if scene is not None else {}
    for e in estimates:
        if e.position is None:
            continue
        x, y = e.position[0], e.position[1]
        colour = "#2ca02c" if e.converged else "#d62728"
        cx, cy = (v if np.isfinite(v) else 0.0 for v in e.region[:2])
        ax.add_patch(mpatches.Rectangle((x - cx / 2, y - cy / 2), cx, cy, fill=False, ec=colour,
                                        lw=1))
        ax.plot(x, y, "o", color=colour, ms=5)
        t = truth.get(e.epc)
        if t is not None:
            ax.plot(t.x, t.y, "k+", ms=8)
            ax.plot([t.x, x], [t.y, y], color="k", lw=0.5, alpha=0.5)
        ax.annotate(e.epc[-4:], (x, y), textcoords="offset points", xytext=(4, 4), fontsize=7)
    handles = [mpatches.Patch(ec="#2ca02c", fill=False, label="converged (region box)"),
               mpatches.Patch(ec="#d62728", fill=False, label="not converged")]
    if truth:
        handles.append(Line2D([], [], color="k", marker="+", ls="", label="truth"))
    ax.legend(handles=[*ax.get_legend_handles_labels()[0], *handles], fontsize=7,
              loc="upper right", framealpha=0.9)
    ax.set(xlim=(x0 - 0.1, x1 + 0.1), ylim=(y0 - 0.1, y1 + 0.1), xlabel="x [m]", ylabel="y [m]",
           title=title, aspect="equal")
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    return path
