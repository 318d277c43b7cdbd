"""Sub-voxel refinement of a tag's peak (``[sar] refine``): candidates, fine grids, lobes.

The coarse hologram P_m of eq. 3.9 finds where to look; the refinement sums
eq. 3.8 again on a grid ``refine_factor`` times finer, ±1 voxel around each
of the ``refine_candidates`` highest local maxima of P_m, and the highest
fine point of all wins. The fine points within ``[sar] region_db`` of it give
the *lobe box* of ``region_box = "lobes"`` (docs/pipeline.md, "Region").
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from rlsar.config import Settings
from rlsar.sar.groups import CoherentGroups, GroupKey, RowRange
from rlsar.sar.hologram import add_likelihood, bin_reads
from rlsar.sar.offsets import ChannelKey
from rlsar.sar.tag_state import ReadZone

Box = tuple[float, float, float]


class Cluster(Protocol):
    """What the refinement reads of a cluster (``rlsar.sar.localizer``'s clusters)."""

    n: int
    weight: float
    counted: bool
    parts: list[RowRange]
    fine: dict[tuple[float, ...], tuple[np.ndarray, int]]
    key: GroupKey | None


@dataclass(frozen=True)
class Refined:
    """A refined peak.

    Attributes:
        position: the peak [m].
        lobes: the lobe box's half-sizes [m]; ``None`` while no cluster is counted.
        phasors: each channel's complex sum at the peak, when asked for.
        coherence: the peak's likelihood over the most it could be, in [0, 1]: Σ w_c P_c / Σ w_c
            of eq. 3.9, or |S|/N of eq. 3.8 for the coherent sum (1: every read in phase).
    """

    position: np.ndarray
    lobes: Box | None
    phasors: dict[ChannelKey, complex] | None = None
    coherence: float = float("nan")


class Refiner:
    """The refinement of one localizer: its kernel and bin size."""

    def __init__(self, settings: Settings,
                 kernel: Callable[[np.ndarray, CoherentGroups], np.ndarray], bin_m: float) -> None:
        self.settings = settings
        self._kernel = kernel
        self._bin_m = bin_m

    def candidates(self, hologram: np.ndarray, zone: ReadZone, peak: int) -> list[np.ndarray]:
        """Voxel centres to refine: the argmax, then the next highest local maxima of P_m.

        ``[sar] refine_candidates`` of them. A long coherent sum (a channel's
        reads over the session) has a main lobe a few centimetres wide, which the
        coarse grid samples wherever its voxel centres happen to fall: a wrong
        lobe's voxel can then outscore the true one's, and only the finer grid tells them apart.
        The voxels of the zone's cut edge are never candidates (:class:`ReadZone`).
        """
        grid = zone.grid
        count = self.settings.sar.refine_candidates
        if count <= 1:
            return [grid.point(peak)]
        maxima = local_maxima(hologram.reshape(grid.shape))
        if zone.edge is not None:  # inside the zone a voxel has its whole-grid neighbours
            maxima = maxima[~zone.edge[maxima]]
        order = maxima[np.argsort(hologram[maxima])[::-1]]
        chosen = [peak] + [int(v) for v in order if v != peak][:count - 1]
        return [grid.point(v) for v in chosen]

    def refine(self, clusters: Sequence[Cluster], centres: list[np.ndarray],
               rotation: Mapping[ChannelKey, complex] | None = None,
               keep_phasors: bool = False) -> Refined:
        """Sub-voxel peak: the weighted sum of eq. 3.9 on a finer grid around each candidate.

        The grid spans ±1 voxel around each candidate; the highest point of
        all of them wins. Each cluster keeps its complex sum on each candidate's
        fine grid; while a candidate stays, only the reads added since are
        summed, and sums around voxels that are no longer candidates are dropped.

        With a ``rotation`` per channel (:mod:`rlsar.sar.offsets`) the channels'
        sums are rotated and added into one coherent sum of eq. 3.8; channels
        without one are left out. Without, the clusters add by eq. 3.9; with
        ``keep_phasors`` each channel's sum at the peak is returned for the offset fit.
        """
        counted = [c for c in clusters if c.counted]
        if rotation is not None:
            counted = [c for c in counted if c.key is not None and c.key[1:] in rotation]
        if not counted:
            return Refined(centres[0], None)
        grids = []
        best_at = (0, 0)
        keys = [tuple(float(v) for v in c) for c in centres]
        for c in clusters:
            for key in [k for k in c.fine if k not in keys]:
                del c.fine[key]
        best, best_value = centres[0], -1.0
        for centre, key in zip(centres, keys, strict=True):
            fine = self.fine_points(centre)
            behind = [c for c in counted if c.fine.get(key, (None, 0))[1] < len(c.parts)]
            if behind:
                new = CoherentGroups.from_row_ranges(
                    [c.parts[c.fine.get(key, (None, 0))[1]:] for c in behind])
                sums = np.asarray(self._kernel(fine, bin_reads(new, self._bin_m)),
                                  dtype=np.complex64)  # single precision, as the kernel sums
                for c, add in zip(behind, sums, strict=True):
                    old = c.fine.get(key)
                    c.fine[key] = (add if old is None else old[0] + add, len(c.parts))
            if rotation is None:
                total = np.zeros(fine.shape[0])
                for c in counted:  # eq. 3.9 on the fine grid, each cluster at its own weight
                    add_likelihood(total, c.fine[key][0], c.weight / c.n)
            else:  # eq. 3.8 over every read, the channels' offsets taken out
                coherent = sum(rotation[c.key[1:]] * c.fine[key][0] for c in counted)
                total = np.abs(coherent) / sum(c.n for c in counted)
            top = int(np.argmax(total))
            if total[top] > best_value:
                best, best_value, best_at = fine[top], float(total[top]), (len(grids), top)
            grids.append((fine, total))
        phasors = None
        if keep_phasors:
            key = keys[best_at[0]]
            phasors = {c.key[1:]: complex(c.fine[key][0][best_at[1]])
                       for c in counted if c.key is not None}
        inside = np.concatenate([fine[total >= self.settings.sar.region_ratio * best_value]
                                 for fine, total in grids])
        g, f = self.settings.grid, self.settings.sar.refine_factor
        half_step = np.array([g.dx, g.dy, g.dz]) / (2 * f)
        half = np.abs(inside - best).max(axis=0) + half_step
        most = 1.0 if rotation is not None else sum(c.weight for c in counted)
        return Refined(best, (float(half[0]), float(half[1]), float(half[2])), phasors,
                       best_value / most if most > 0 else float("nan"))

    def fine_points(self, centre: np.ndarray) -> np.ndarray:
        """The refinement grid: ``refine_factor`` points per voxel, ±1 voxel around ``centre``."""
        f = self.settings.sar.refine_factor
        g = self.settings.grid
        r = self.settings.region
        axes = []
        for c, d, (lo, hi) in zip(centre, (g.dx, g.dy, g.dz), (r.x, r.y, r.z), strict=True):
            axis = c + d * np.arange(-f, f + 1) / f
            axes.append(axis[(axis >= lo - 1e-9) & (axis <= hi + 1e-9)])
        gx, gy, gz = np.meshgrid(*axes, indexing="ij")
        return np.column_stack([gx.ravel(), gy.ravel(), gz.ravel()])


def local_maxima(cube: np.ndarray) -> np.ndarray:
    """Flat indices of the voxels no neighbour (26-connected) exceeds."""
    padded = np.pad(cube, 1, mode="constant", constant_values=-np.inf)
    nx, ny, nz = cube.shape
    top = np.full(cube.shape, -np.inf)
    for dx in range(3):
        for dy in range(3):
            for dz in range(3):
                if (dx, dy, dz) != (1, 1, 1):
                    np.maximum(top, padded[dx:dx + nx, dy:dy + ny, dz:dz + nz], out=top)
    return np.flatnonzero((cube >= top).ravel())
