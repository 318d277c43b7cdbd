"""The refined peak's spread from the session's own reads: a delete-a-block jackknife of the aperture.

The region's σ (:mod:`rlsar.sar.confidence`) is fitted in one room; in another
the hologram can peak where the tag is not, by more than that σ allows. The
reads themselves say how far: the tag's reads are split into ``[sar]
region_jackknife_blocks`` blocks of equal read counts along the aperture's
principal axis, the hologram (eq. 3.9, or the coherent sum of eq. 3.8) is
summed on a grid around the estimate with each block left out in turn, and the
spread of those K peaks is the jackknife's standard error of the peak along
each axis (docs/pipeline.md, "Region"). The grid reaches farther than the
refinement's ±1 voxel: a peak without a block can land beyond the lobe the
refinement measured. No library here has Student's quantile (scipy is not a
dependency of the core), so :func:`t_quantile` sums it in closed form.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence

import numpy as np

from rlsar.config import Settings
from rlsar.sar.groups import CoherentGroups, GroupKey, RowRange
from rlsar.sar.hologram import bin_reads
from rlsar.sar.offsets import ChannelKey

Box = tuple[float, float, float]
Kernel = Callable[[np.ndarray, CoherentGroups], np.ndarray]
POINTS_PER_AXIS = 19  # the jackknife grid's points along each axis (9 either side of the estimate)


def jackknife_axes(settings: Settings, centre: np.ndarray) -> tuple[np.ndarray, ...]:
    """The jackknife grid's coordinates along x, y and z around ``centre`` [m], inside the region.

    It reaches eq. 3.13's bound on each axis (c_x, c_y, c_z) either side of the
    estimate: a peak that moves farther makes the region too wide to converge
    whatever else it holds. So its reach is the same on any voxel grid.
    """
    r, c = settings.region, settings.convergence
    half = POINTS_PER_AXIS // 2
    axes = []
    for at, reach, (lo, hi) in zip(centre, (c.cx, c.cy, c.cz), (r.x, r.y, r.z), strict=True):
        axis = at + reach * np.arange(-half, half + 1) / half
        axes.append(axis[(axis >= lo - 1e-9) & (axis <= hi + 1e-9)])
    return tuple(axes)


def grid_peak(cube: np.ndarray, axes: Sequence[np.ndarray]) -> np.ndarray:
    """The peak of a hologram on a regular grid [m], placed between grid points by a parabola.

    Along each axis the three values around the argmax fit a parabola whose
    vertex (within half a step) is the peak: a block that shifts the peak by
    less than a step then moves it by as little, where the bare argmax would
    jump a whole step or not at all.
    """
    idx = np.unravel_index(int(np.argmax(cube)), cube.shape)
    out = np.zeros(3)
    for a, coords in enumerate(axes):
        i = idx[a]
        out[a] = coords[i]
        if 0 < i < len(coords) - 1:
            at = list(idx)
            at[a] = i - 1
            lo = cube[tuple(at)]
            at[a] = i + 1
            hi = cube[tuple(at)]
            curve = lo - 2 * cube[idx] + hi
            if curve < 0:
                shift = float(np.clip(0.5 * (lo - hi) / curve, -0.5, 0.5))
                out[a] += shift * (coords[i + 1] - coords[i])
    return out


def t_quantile(coverage: float, dof: int) -> float:
    """The t where P(|T| ≤ t) = ``coverage`` for Student's T with ``dof`` degrees of freedom.

    The jackknife's standard error from K blocks has K − 1 degrees of
    freedom, so its interval is Student's, not the normal one. P(|T| ≤ t) is
    summed in closed form for whole ``dof`` (Abramowitz & Stegun 26.7.3–4) and
    inverted by bisection.
    """
    def inside(t: float) -> float:
        theta = math.atan(t / math.sqrt(dof))
        c2, term = math.cos(theta) ** 2, 1.0
        if dof % 2:  # odd: (2/π)(θ + sin θ cos θ Σ)
            total = 0.0 if dof == 1 else 1.0
            for j in range(1, (dof - 1) // 2):
                term *= c2 * (2 * j) / (2 * j + 1)
                total += term
            return 2 / math.pi * (theta + math.sin(theta) * math.cos(theta) * total)
        total = 1.0  # even: sin θ Σ
        for j in range(1, dof // 2):
            term *= c2 * (2 * j - 1) / (2 * j)
            total += term
        return math.sin(theta) * total

    lo, hi = 0.0, 1.0
    while inside(hi) < coverage:
        hi *= 2
    for _ in range(100):
        mid = (lo + hi) / 2
        lo, hi = (mid, hi) if inside(mid) < coverage else (lo, mid)
    return (lo + hi) / 2


def aperture_blocks(positions: np.ndarray, blocks: int) -> np.ndarray:
    """Block index of each read: K shares of equal read counts along the aperture's principal axis.

    Args:
        positions: antenna position of each read, shape (n, 3) [m].
        blocks: the number of blocks K.
    """
    xy = positions[:, :2] - positions[:, :2].mean(axis=0)
    axis = np.linalg.eigh(xy.T @ xy)[1][:, -1]  # the direction of the widest spread
    along = xy @ axis
    rank = np.empty(len(along), dtype=np.int64)
    rank[np.argsort(along, kind="stable")] = np.arange(len(along))
    return rank * blocks // max(1, len(along))


def peak_spread(axes: Sequence[np.ndarray], parts: Sequence[Sequence[RowRange]],
                keys: Sequence[GroupKey | None], weights: Sequence[float], blocks: int,
                kernel: Kernel, bin_m: float,
                rotation: Mapping[ChannelKey, complex] | None = None) -> Box:
    """The jackknife standard error of the hologram's peak on the grid ``axes`` span, per axis [m].

    Args:
        axes: the jackknife grid's coordinates along x, y and z [m] (:func:`jackknife_axes`).
        parts: each counted cluster's reads.
        keys: each cluster's (EPC, antenna, channel), for the ``rotation``.
        weights: each cluster's w of eq. 3.9.
        blocks: K, the blocks left out one at a time.
        kernel: the localizer's eq. 3.8 kernel.
        bin_m: its read bin [m] (:func:`rlsar.sar.hologram.bin_reads`).
        rotation: per channel, the offset that makes the channels one coherent sum;
            None: the clusters add by eq. 3.9.
    """
    gx, gy, gz = np.meshgrid(*axes, indexing="ij")
    points = np.column_stack([gx.ravel(), gy.ravel(), gz.ravel()])
    shape = gx.shape
    groups = CoherentGroups.from_row_ranges([list(p) for p in parts])
    if groups.n_reads < 2 * blocks:
        return (0.0, 0.0, 0.0)
    cluster = np.repeat(np.arange(groups.n_groups), groups.sizes)
    block = aperture_blocks(groups.positions, blocks)
    order = np.lexsort((block, cluster))  # rows by (cluster, block): one group each
    cell = cluster[order] * blocks + block[order]
    starts = np.flatnonzero(np.r_[True, cell[1:] != cell[:-1]])
    offsets = np.r_[starts, len(cell)].astype(np.int64)
    amplitude = None if groups.amplitude is None else groups.amplitude[order]
    split = CoherentGroups(groups.positions[order], groups.phase_rad[order],
                           groups.wavenumber[order], offsets, amplitude=amplitude)
    sums = np.asarray(kernel(points, bin_reads(split, bin_m)), dtype=np.complex64)  # as the kernel sums
    n_clusters = groups.n_groups
    owner = cell[starts]
    of_cluster, of_block = owner // blocks, owner % blocks  # each row of sums: one (cluster, block)
    size = np.diff(offsets).astype(np.float64)  # reads, as a cluster's n counts them
    in_block = [np.flatnonzero(of_block == b) for b in range(blocks)]  # at most one row per cluster
    whole = np.zeros((n_clusters, points.shape[0]), dtype=np.complex64)
    for mine in in_block:  # the sum over K, block by block
        whole[of_cluster[mine]] += sums[mine]
    reads = np.bincount(of_cluster, weights=size, minlength=n_clusters)
    turn = None if rotation is None else np.array([rotation[k[1:]] for k in keys])
    peaks = np.zeros((blocks, 3))
    for b, mine in enumerate(in_block):
        left, count = whole.copy(), reads.copy()
        left[of_cluster[mine]] -= sums[mine]
        count[of_cluster[mine]] -= size[mine]
        if turn is None:  # eq. 3.9: each cluster at its own weight
            scale = np.where(count > 0, np.asarray(weights) / np.maximum(count, 1e-12), 0.0)
            hologram = scale @ np.abs(left)
        else:  # eq. 3.8 over every read, the channels' offsets taken out
            hologram = np.abs(turn @ left) / max(1e-12, count.sum())
        peaks[b] = grid_peak(hologram.reshape(shape), axes)
    sd = np.sqrt((blocks - 1) / blocks * ((peaks - peaks.mean(axis=0)) ** 2).sum(axis=0))
    return (float(sd[0]), float(sd[1]), float(sd[2]))
