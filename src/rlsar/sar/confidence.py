"""Confidence metrics of thesis §3.2.4: interval, dilution of precision, convergence."""

from __future__ import annotations

import math

import numpy as np

from rlsar.config import ConvergenceConfig
from rlsar.sar.hologram import VoxelGrid


def confidence_interval(
    hologram: np.ndarray, grid: VoxelGrid, ratio: float
) -> tuple[float, float, float]:
    """Span (c_x, c_y, c_z) [m] of every voxel within the interval of the peak (§3.2.4).

    A voxel is inside when its likelihood is at least ``ratio`` times the
    maximum; ``ratio`` is 10^(dB/20) when the −0.75 dB of the thesis is read
    as amplitude (``interval_scale = "amplitude"``, the default: P of eq. 3.8
    is a magnitude) or 10^(dB/10) as power. The span along an axis is the
    distance between the outermost voxel centres inside, so a lone peak
    voxel has span 0.

    Args:
        hologram: likelihoods, flat (grid.size,) in the grid's C order.
        grid: the voxel grid.
        ratio: fraction of the peak that bounds the interval, in (0, 1).
    """
    cube = hologram.reshape(grid.shape)
    peak = cube.max()
    if not peak > 0:
        return (math.inf, math.inf, math.inf)
    inside = cube >= ratio * peak
    spans = []
    for axis, coords in enumerate((grid.xs, grid.ys, grid.zs)):
        others = tuple(a for a in range(3) if a != axis)
        hit = np.flatnonzero(inside.any(axis=others))
        spans.append(float(coords[hit[-1]] - coords[hit[0]]))
    return (spans[0], spans[1], spans[2])


def dilution_of_precision(antenna_xyz: np.ndarray, estimate: np.ndarray) -> float:
    """Horizontal DoP of thesis eq. 3.11–3.12 for reads taken at ``antenna_xyz``.

    Row k of A is ((x_k − x̂)/R_k, (y_k − ŷ)/R_k) with R_k the 3D distance from
    the antenna to the estimate; DoP = sqrt(tr((AᵀA)⁻¹)). A degenerate
    geometry gives ``inf``: fewer than two reads, rows of A that are
    collinear, or every antenna position on one straight line (from a line
    aperture the tag's offset across the line cannot be told from its
    height, so its horizontal position is not observable).

    Args:
        antenna_xyz: antenna position of each read, shape (k, 3) [m].
        estimate: estimated tag position (x̂, ŷ, ẑ) [m].
    """
    if antenna_xyz.shape[0] < 2 or _on_one_line(antenna_xyz[:, :2]):
        return math.inf
    diff = antenna_xyz - np.asarray(estimate, dtype=np.float64)[None, :]
    r = np.sqrt(np.einsum("ij,ij->i", diff, diff))
    r = np.where(r > 0, r, np.inf)
    ax, ay = diff[:, 0] / r, diff[:, 1] / r
    sxx, syy, sxy = float(ax @ ax), float(ay @ ay), float(ax @ ay)
    det = sxx * syy - sxy * sxy
    # (AᵀA)⁻¹ has trace (sxx + syy)/det; a det that is tiny next to the
    # squared trace means the rows are (numerically) collinear.
    if not det > 1e-12 * (sxx + syy) ** 2 or not det > 0:
        return math.inf
    return math.sqrt((sxx + syy) / det)


def is_converged(
    interval: tuple[float, float, float], dop: float, criteria: ConvergenceConfig
) -> bool:
    """Convergence criteria of thesis eq. 3.13: every bound strict."""
    cx, cy, cz = interval
    return cx < criteria.cx and cy < criteria.cy and cz < criteria.cz and dop < criteria.dop


LINE_TOLERANCE_M = 1e-4  # [m] spread across the principal axis below which reads lie on a line


def _on_one_line(xy: np.ndarray) -> bool:
    """True when the antenna positions (k, 2) lie on one straight line (within 0.1 mm)."""
    centred = xy - xy.mean(axis=0)
    cov = centred.T @ centred / xy.shape[0]
    smallest = float(np.linalg.eigvalsh(cov)[0])
    return smallest < LINE_TOLERANCE_M**2
