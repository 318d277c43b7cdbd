"""The peak the hologram would have over a reflecting floor: a rival the region reaches.

A strong floor bounce biases the direct-path hologram of eq. 3.8 in height,
and every part of the aperture shares the bias, so the jackknife
(:mod:`rlsar.sar.jackknife`) cannot see it. The reads cannot tell which floor
the room has either. So where ``[sar] region_floor_reflection`` names a Γ the
site may have, the tag's reads are summed again with that floor's image in the
steering phase (:class:`rlsar.sar.hologram.FloorImage`) on a grid of the
refinement's steps that is tall and narrow around the estimate (the floor
moves the peak in height), and the region reaches that hologram's peak as
well as its own (docs/pipeline.md, "Region").
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np

from rlsar.config import Settings
from rlsar.sar.groups import CoherentGroups, GroupKey, RowRange
from rlsar.sar.hologram import KERNELS, bin_reads, floor_kernel
from rlsar.sar.jackknife import Kernel, grid_peak
from rlsar.sar.offsets import ChannelKey

ACROSS_STEPS = 3  # refinement steps either side of the estimate across the height axis
Box = tuple[float, float, float]


class FloorRival:
    """``[sar] region_floor_reflection``: the region widened to the peak over that floor."""

    def __init__(self, settings: Settings, bin_m: float) -> None:
        self.settings = settings
        self._kernel = floor_kernel(KERNELS[settings.sar.kernel], settings,
                                    settings.sar.region_floor_reflection)
        self._bin_m = bin_m
        g, f = settings.grid, settings.sar.refine_factor
        self._step = np.array([g.dx, g.dy, g.dz]) / f  # the floor's peak is placed within a step

    def widen(self, region: Box, position: np.ndarray, parts: Sequence[Sequence[RowRange]],
              keys: Sequence[GroupKey | None], weights: Sequence[float],
              rotation: Mapping[ChannelKey, complex] | None = None) -> Box:
        """``region`` (full sizes [m], centred on ``position``) grown to reach the floor's peak."""
        rival = floor_peak(floor_axes(self.settings, position), parts, keys, weights,
                           self._kernel, self._bin_m, rotation)
        if rival is None:
            return region
        reach = 2 * (np.abs(rival - np.asarray(position)) + self._step)
        return (max(region[0], float(reach[0])), max(region[1], float(reach[1])),
                max(region[2], float(reach[2])))


def floor_axes(settings: Settings, centre: np.ndarray) -> tuple[np.ndarray, ...]:
    """The grid the floor's peak is sought on, around ``centre`` [m], inside the region.

    At the refinement's fine steps (the lobe in height is a few centimetres: a
    coarser step lands on the floor model's ripples): ``ACROSS_STEPS`` either
    side along x and y, and along z as far as eq. 3.13's bound c_z either side
    (as the jackknife's grid reaches).
    """
    g, f = settings.grid, settings.sar.refine_factor
    r, c = settings.region, settings.convergence
    axes = []
    for at, step, n, (lo, hi) in zip(centre, (g.dx / f, g.dy / f, g.dz / f),
                                     (ACROSS_STEPS, ACROSS_STEPS, math.ceil(c.cz / (g.dz / f))),
                                     (r.x, r.y, r.z), strict=True):
        axis = at + step * np.arange(-n, n + 1)
        axes.append(axis[(axis >= lo - 1e-9) & (axis <= hi + 1e-9)])
    return tuple(axes)


def floor_peak(axes: Sequence[np.ndarray], parts: Sequence[Sequence[RowRange]],
               keys: Sequence[GroupKey | None], weights: Sequence[float], kernel: Kernel,
               bin_m: float, rotation: Mapping[ChannelKey, complex] | None = None) -> np.ndarray | None:
    """The peak [m] of the hologram ``kernel`` sums on the grid ``axes`` span (None: no reads).

    Args:
        axes: the grid's coordinates along x, y and z [m] (:func:`floor_axes`).
        parts: each counted cluster's reads.
        keys: each cluster's (EPC, antenna, channel), for the ``rotation``.
        weights: each cluster's w of eq. 3.9.
        kernel: eq. 3.8's kernel with the floor image bound (:func:`rlsar.sar.hologram.floor_kernel`).
        bin_m: the localizer's read bin [m].
        rotation: per channel, the offset that makes the channels one coherent sum;
            None: the clusters add by eq. 3.9.
    """
    groups = CoherentGroups.from_row_ranges([list(p) for p in parts])
    if groups.n_reads == 0:
        return None
    gx, gy, gz = np.meshgrid(*axes, indexing="ij")
    points = np.column_stack([gx.ravel(), gy.ravel(), gz.ravel()])
    sums = np.asarray(kernel(points, bin_reads(groups, bin_m)), dtype=np.complex64)
    size = groups.sizes.astype(np.float64)
    if rotation is None:  # eq. 3.9: each cluster at its own weight
        hologram = (np.asarray(weights) / size) @ np.abs(sums)
    else:  # eq. 3.8 over every read, the channels' offsets taken out
        turn = np.array([rotation[k[1:]] for k in keys])
        hologram = np.abs(turn @ sums) / size.sum()
    return grid_peak(hologram.reshape(gx.shape), axes)
