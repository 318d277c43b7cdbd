"""Confidence metrics of thesis §3.2.4: interval, region, dilution of precision, convergence.

The thesis' interval (c_x, c_y, c_z) is the span of the voxel *centres* whose
likelihood is within −0.75 dB of the peak; on the thesis grid it is often one
voxel, span 0, and a box of that size around the estimate almost never holds
the tag. The *region* is the box rlsar reports as "the tag is in here": the
full extent of those voxels around the (refined) estimate, scaled so that it
holds the tag with the configured coverage (docs/pipeline.md, "Region").
"""

from __future__ import annotations

import bisect
import math
from statistics import NormalDist

import numba
import numpy as np

from rlsar.config import ConvergenceConfig, SarConfig
from rlsar.sar.hologram import VoxelGrid
from rlsar.sar.jackknife import t_quantile
from rlsar.sar.refine import local_maxima

Box = tuple[float, float, float]
LINE_TOLERANCE_M = 1e-4  # [m] spread across the principal axis below which reads lie on a line
# a tag's aperture whose reads spread less than this across its principal axis (RMS, in λ) is a
# line as far as its hologram's lobes go
LINE_WAVELENGTHS = 0.25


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
    bounds = _level_set_centres(hologram, grid, ratio)
    if bounds is None:
        return (math.inf, math.inf, math.inf)
    (x0, x1), (y0, y1), (z0, z1) = bounds
    return (x1 - x0, y1 - y0, z1 - z0)


def _level_set_centres(
    hologram: np.ndarray, grid: VoxelGrid, ratio: float
) -> list[tuple[float, float]] | None:
    """Per axis, the outermost centres of the voxels at least ``ratio`` times the peak [m]."""
    cube = hologram.reshape(grid.shape)
    peak = cube.max()
    if not peak > 0:
        return None
    inside = cube >= ratio * peak
    out = []
    for axis, coords in enumerate((grid.xs, grid.ys, grid.zs)):
        others = tuple(a for a in range(3) if a != axis)
        hit = np.flatnonzero(inside.any(axis=others))
        out.append((float(coords[hit[0]]), float(coords[hit[-1]])))
    return out


def voxel_box(
    hologram: np.ndarray, grid: VoxelGrid, ratio: float, estimate: np.ndarray,
    voxel: tuple[float, float, float],
) -> Box:
    """Half-sizes [m] of the box centred on ``estimate`` that holds every voxel above ``ratio`` whole.

    The voxels whose likelihood is at least ``ratio`` times the peak
    (``[sar] region_db`` below it) are taken with their full extent, ± half a
    voxel around their centres; along each axis the half-size is the distance
    from the estimate to the farther edge. A lone peak voxel with the estimate
    at its centre gives (d/2, d/2, d/2).
    """
    bounds = _level_set_centres(hologram, grid, ratio)
    if bounds is None:
        return (math.inf, math.inf, math.inf)
    half = [max(estimate[a] - (lo - voxel[a] / 2), (hi + voxel[a] / 2) - estimate[a])
            for a, (lo, hi) in enumerate(bounds)]
    return (float(half[0]), float(half[1]), float(half[2]))


def rival_lobes(hologram: np.ndarray, grid: VoxelGrid, ratio: float, estimate: np.ndarray,
                edge: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """P_m's rival lobes: their centres [m], shape (r, 3), and their likelihoods over the peak's.

    A rival is a local maximum (26-connected) whose likelihood is at least
    ``ratio`` times the highest one's and whose voxel is not the estimate's
    own (more than a voxel from it along some axis); voxels on the read
    zone's cut ``edge`` are not lobes.
    """
    flat = hologram.ravel()
    maxima = local_maxima(hologram.reshape(grid.shape))
    if edge is not None:
        maxima = maxima[~edge.ravel()[maxima]]
    if maxima.size == 0:
        return np.zeros((0, 3)), np.zeros(0)
    height = flat[maxima] / flat[maxima].max()
    high = height >= ratio
    ix, iy, iz = np.unravel_index(maxima[high], grid.shape)
    centres = np.column_stack([grid.xs[ix], grid.ys[iy], grid.zs[iz]])
    step = np.array([_step(grid.xs), _step(grid.ys), _step(grid.zs)])
    away = np.any(np.abs(centres - estimate) > step + 1e-9, axis=1)
    return centres[away], height[high][away]


def lobe_centroid(peak: np.ndarray, rivals: np.ndarray, heights: np.ndarray,
                  power: float) -> np.ndarray:
    """The centroid [m] of the peak (weight 1) and its rival lobes, each weighted by height^power.

    Where the reads cannot tell which lobe holds the tag, the point that
    minimises the expected squared error is the lobes' mean under the
    likelihood, not the highest of them; the power tempers P_m into that
    likelihood (P_m is a sum of magnitudes, far flatter than a probability).
    """
    weights = np.concatenate([[1.0], heights ** power])
    return (weights[:, None] * np.vstack([peak, rivals])).sum(axis=0) / weights.sum()


def on_a_line(positions: np.ndarray, width_m: float) -> bool:
    """Whether antenna ``positions`` (n, 3) [m] lie on a line: RMS spread across it under ``width_m``.

    On a line aperture (a rail along an aisle, one pass) the hologram's second
    lobes can win over the tag's own, in depth and along the line; leaving
    blocks of the aperture out does not show it, as every block hears the same
    room. On real reads (AdaRF, docs/benchmarks.md) such lobes held most of the
    23–41 % of tags the region missed. A track's second axis suppresses them.
    """
    if positions.shape[0] < 2:
        return True
    xy = positions[:, :2] - positions[:, :2].mean(axis=0)
    across = float(np.linalg.eigvalsh(xy.T @ xy / positions.shape[0])[0])
    return math.sqrt(max(0.0, across)) < width_m


def _step(axis: np.ndarray) -> float:
    return float(axis[1] - axis[0]) if axis.shape[0] > 1 else 0.0


def rival_reach(rivals: np.ndarray, estimate: np.ndarray) -> Box:
    """Half-sizes [m] of the box centred on ``estimate`` that reaches every rival lobe's centre."""
    if rivals.shape[0] == 0:
        return (0.0, 0.0, 0.0)
    far = np.abs(rivals - estimate).max(axis=0)
    return (float(far[0]), float(far[1]), float(far[2]))


def region_sigma(sar: SarConfig, coherence: float = math.nan) -> float:
    """The spread σ of a tag's error over its box: one per configuration, or per coherence bin.

    With ``[sar] region_coherence`` (ascending bin edges) and ``region_sigmas``
    (one more value than edges), a tag whose refined peak has coherence c
    (``TagEstimate.coherence``) takes the σ of its bin: split-conformal
    calibration in bins of a score of the tag's own hologram (Mondrian), so
    that a clean peak gets a tight region and a multipath-hit one a wide one.
    A tag without a coherence takes the widest.
    """
    if not sar.region_coherence:
        return sar.region_sigma
    if math.isnan(coherence):
        return max(sar.region_sigmas)
    return sar.region_sigmas[bisect.bisect_right(sar.region_coherence, coherence)]


def region_scale(sar: SarConfig, coherence: float = math.nan) -> float:
    """Factor from the box's half-sizes to the region's at ``sar.region_level``.

    The model: the error along each axis, over that axis' box half-size, is
    normal with spread σ (:func:`region_sigma`, fitted on held-out simulated
    sessions, docs/pipeline.md), the three axes independent. The box holds the
    tag with probability ``region_level`` when each axis holds it with
    probability level^(1/3).
    """
    per_axis = sar.region_level ** (1.0 / 3.0)
    return region_sigma(sar, coherence) * NormalDist().inv_cdf((1.0 + per_axis) / 2.0)


def region_sizes(half_box: Box, sar: SarConfig, coherence: float = math.nan,
                 spread: Box = (0.0, 0.0, 0.0)) -> Box:
    """The region's full sizes (c_x, c_y, c_z) [m]: the box scaled to the coverage.

    ``[sar] region_axis_factors`` stretches σ per axis (a site fit on surveyed
    tags measures that a real room errs more along one axis than another), and
    ``region_margin_m`` adds a floor to each half-size: on real reads the
    hologram's box can be centimetres where the error is decimetres. Along an
    axis where the peak's jackknife ``spread`` (:mod:`rlsar.sar.jackknife`)
    says more, the region is Student's interval of that standard error (K − 1
    degrees of freedom for K blocks) at the same per-axis coverage: the
    session's own reads widen it where the fitted σ does not hold.
    """
    k = 2.0 * region_scale(sar, coherence)
    jack = jackknife_half(spread, sar)
    (fx, fy, fz), (mx, my, mz) = sar.region_axis_factors, sar.region_margin_m
    return (max(k * fx * half_box[0] + 2 * mx, 2 * jack[0]),
            max(k * fy * half_box[1] + 2 * my, 2 * jack[1]),
            max(k * fz * half_box[2] + 2 * mz, 2 * jack[2]))


def jackknife_half(spread: Box, sar: SarConfig) -> Box:
    """Half-sizes [m] of Student's interval of the peak's jackknife standard error, per axis.

    t at each axis' share level^(1/3) of ``region_level``, K − 1 degrees of
    freedom for ``region_jackknife_blocks`` = K; zeros when the jackknife is off.
    """
    blocks = sar.region_jackknife_blocks
    t = t_quantile(sar.region_level ** (1.0 / 3.0), blocks - 1) if blocks >= 2 else 0.0
    return (t * spread[0], t * spread[1], t * spread[2])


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
    if antenna_xyz.shape[0] < 2:
        return math.inf
    est = np.asarray(estimate, dtype=np.float64)
    sxx, syy, sxy, spread = _dop_sums(np.ascontiguousarray(antenna_xyz, dtype=np.float64),
                                      float(est[0]), float(est[1]), float(est[2]))
    if spread < LINE_TOLERANCE_M**2:  # every position on one straight line
        return math.inf
    det = sxx * syy - sxy * sxy
    # (AᵀA)⁻¹ has trace (sxx + syy)/det; a det that is tiny next to the
    # squared trace means the rows are (numerically) collinear.
    if not det > 1e-12 * (sxx + syy) ** 2 or not det > 0:
        return math.inf
    return math.sqrt((sxx + syy) / det)


@numba.njit(cache=True)
def _dop_sums(xyz, ex, ey, ez):  # pragma: no cover - jitted
    """AᵀA of eq. 3.11 (sxx, syy, sxy), and the smaller variance of the (x, y) positions."""
    n = xyz.shape[0]
    sxx = syy = sxy = 0.0
    mx = my = 0.0
    for k in range(n):
        mx += xyz[k, 0]
        my += xyz[k, 1]
    mx /= n
    my /= n
    cxx = cyy = cxy = 0.0
    for k in range(n):
        dx, dy, dz = xyz[k, 0] - ex, xyz[k, 1] - ey, xyz[k, 2] - ez
        r = math.sqrt(dx * dx + dy * dy + dz * dz)
        if r > 0:
            ax, ay = dx / r, dy / r
            sxx += ax * ax
            syy += ay * ay
            sxy += ax * ay
        ux, uy = xyz[k, 0] - mx, xyz[k, 1] - my
        cxx += ux * ux
        cyy += uy * uy
        cxy += ux * uy
    cxx /= n
    cyy /= n
    cxy /= n
    # smaller eigenvalue of the 2 × 2 covariance [[cxx, cxy], [cxy, cyy]]
    half_trace = 0.5 * (cxx + cyy)
    spread = half_trace - math.sqrt(max(0.25 * (cxx - cyy) ** 2 + cxy * cxy, 0.0))
    return sxx, syy, sxy, spread


BOUND_NAMES = ("c_x", "c_y", "c_z", "dop")  # the four bounds of eq. 3.13, in this order


def exceeded_bounds(box: Box, dop: float, criteria: ConvergenceConfig) -> list[str]:
    """The bounds of thesis eq. 3.13 a box's sizes (c_x, c_y, c_z) and DoP do not meet (strictly)."""
    bounds = (criteria.cx, criteria.cy, criteria.cz, criteria.dop)
    return [name for name, value, bound in zip(BOUND_NAMES, (*box, dop), bounds, strict=True)
            if not value < bound]


def is_converged(box: Box, dop: float, criteria: ConvergenceConfig) -> bool:
    """Convergence criteria of thesis eq. 3.13 on a box's sizes (c_x, c_y, c_z): every bound strict.

    The caller passes the box ``criteria.box`` names: the thesis interval or the region.
    """
    return not exceeded_bounds(box, dop, criteria)
