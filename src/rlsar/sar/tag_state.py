"""What the localizer keeps per tag: its clusters, its hologram and its read zone.

The *read zone* bounds where a tag can be (``[sar] read_range_m``): a reader
hears a tag only within a horizontal distance R of the antenna, so the tag
lies within R of every antenna position that heard it, inside the box
[max x − R, min x + R] × [max y − R, min y + R] of its first scan's reads (one
voxel wider, so that the peak and its level sets are not cut at the edge).
Its hologram and its clusters' sums of eq. 3.8 cover that box alone: on a
store-sized track a tag's zone is a few metres of it, and the memory per tag
no longer grows with the track.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

from rlsar.sar.estimate import TagEstimate
from rlsar.sar.groups import GroupKey, RowRange
from rlsar.sar.hologram import VoxelGrid
from rlsar.sar.offsets import ChannelKey


def read_zone(grid: VoxelGrid, antenna: np.ndarray, read_range_m: float) -> ReadZone:
    """The voxels within ``read_range_m`` (horizontally) of every antenna position, one voxel wider.

    An infinite range, or reads farther apart than twice the range along an
    axis (the range is wrong for this reader), leave that axis whole.
    """
    if not math.isfinite(read_range_m):
        return ReadZone(grid)
    zone, cut = [], []
    for axis, centres in ((0, grid.xs), (1, grid.ys)):
        step = float(centres[1] - centres[0]) if centres.shape[0] > 1 else 0.0
        lo = float(antenna[:, axis].max()) - read_range_m - step
        hi = float(antenna[:, axis].min()) + read_range_m + step
        inside = np.flatnonzero((centres >= lo - 1e-9) & (centres <= hi + 1e-9))
        if inside.size == 0:
            inside = np.arange(centres.shape[0])
        zone.append(slice(int(inside[0]), int(inside[-1]) + 1))
        cut.append((inside[0] > 0, inside[-1] < centres.shape[0] - 1))
    (sx, sy), sub = zone, VoxelGrid(grid.xs[zone[0]], grid.ys[zone[1]], grid.zs)
    edge = None
    if any(any(c) for c in cut):
        mask = np.zeros(sub.shape, dtype=bool)
        for axis, (low, high) in enumerate(cut):
            index: list[slice | int] = [slice(None)] * 3
            for side, is_cut in ((0, low), (-1, high)):
                if is_cut:
                    index[axis] = side
                    mask[tuple(index)] = True
        edge = mask.ravel()
    return ReadZone(sub, (sx, sy), edge)


@dataclass(frozen=True)
class ReadZone:
    """A tag's read zone: its voxels, where they sit in the whole grid, and its cut edge.

    ``edge`` marks the zone's outermost layer on the sides it was cut (None:
    none): those voxels lie beyond the range and are there only so that the
    voxels inside have all their neighbours, so no peak is taken on them.
    """

    grid: VoxelGrid
    zone: tuple[slice, slice] = (slice(None), slice(None))
    edge: np.ndarray | None = None

    def peak(self, hologram: np.ndarray) -> int:
        """The flat index of P_m's highest voxel inside the zone (eq. 3.10)."""
        if self.edge is None:
            return int(np.argmax(hologram))
        return int(np.argmax(np.where(self.edge, -np.inf, hologram)))


@dataclass
class ClusterState:
    """A cluster that may still grow: its complex sum, read count and share of P_m."""

    total: np.ndarray | None  # S of eq. 3.8, complex (M,); None once closed
    n: int
    pending: list[np.ndarray] = field(default_factory=list)  # antenna rows not yet counted
    parts: list[RowRange] = field(default_factory=list)  # its reads: for refinement, or its sum
    # once it reaches the minimum read count (below it, ``total`` is None)
    weight: float = 0.0  # w of eq. 3.9 (its maximum), while counted
    scale: float = 0.0  # w / n at the last count: the cluster adds scale·|S| to P_m
    counted: bool = False  # it has reached the minimum read count and is in P_m
    # S of eq. 3.8 on the refinement grid around each candidate peak, and over how many parts
    fine: dict[tuple[float, ...], tuple[np.ndarray, int]] = field(default_factory=dict)
    key: GroupKey | None = None  # (EPC, antenna, channel) of its reads

    def close(self) -> None:
        """No read can extend it any more: keep only what the refinement needs.

        A hopping reader leaves hundreds of closed clusters per tag; their
        voxel-sized sums were most of a realistic session's memory. Its share
        of P_m stays as it was last counted.
        """
        self.total = None
        self.pending = []
        if not self.counted:
            self.parts = []  # it never reached the minimum: nothing reads them


@dataclass
class TagState:
    """What the localizer keeps of one target tag (see :class:`rlsar.sar.localizer.Localizer`)."""

    hologram: np.ndarray  # P_m of eq. 3.9 over ``grid`` (empty before the tag's first reads)
    reads: int = 0
    antenna_parts: list[np.ndarray] = field(default_factory=list)
    open: dict[GroupKey, ClusterState] = field(default_factory=dict)
    refine_clusters: list[ClusterState] = field(default_factory=list)
    estimate: TagEstimate | None = None  # on this tag's reads alone (clusters or channels)
    candidates: list[np.ndarray] = field(default_factory=list)  # the voxels refined last
    phasors: dict[ChannelKey, complex] = field(default_factory=dict)  # Z_mc at the estimate
    coherent: tuple[int, TagEstimate] | None = None  # (offset table version, estimate)
    frozen: bool = False
    zone: ReadZone | None = None  # the voxels its hologram covers, set at its first reads

    def result(self) -> TagEstimate | None:
        """The estimate the localizer reports: the coherent one where there is one."""
        return self.coherent[1] if self.coherent is not None else self.estimate

    def fork(self, detached: bool = False) -> TagState:
        """A copy that later updates of either leave the other untouched (see :meth:`Localizer.fork`)."""
        if self.frozen:  # nothing of a frozen tag changes again
            return self
        clusters: dict[int, ClusterState] = {}

        def twin(c: ClusterState) -> ClusterState:
            new = clusters.get(id(c))
            if new is None:  # the sum grows in place; the rest is replaced, never changed
                total = None if c.total is None or detached else c.total.copy()
                new = dataclasses.replace(c, total=total, pending=[] if detached else list(c.pending),
                                          parts=list(c.parts), fine=dict(c.fine))
                clusters[id(c)] = new
            return new

        return dataclasses.replace(
            self, hologram=self.hologram.copy(), antenna_parts=list(self.antenna_parts),
            open={} if detached else {k: twin(c) for k, c in self.open.items()},
            refine_clusters=[twin(c) for c in self.refine_clusters])

    def fine_bytes(self) -> int:
        """Bytes of the refinement's fine-grid sums its clusters keep (``[sar] refine_cache_mb``)."""
        return sum(f.nbytes for c in self.refine_clusters for f, _ in c.fine.values())

    def antenna_xyz(self) -> np.ndarray:
        """Antenna positions of the reads its hologram used, shape (k, 3) [m]."""
        if len(self.antenna_parts) > 1:
            self.antenna_parts = [np.concatenate(self.antenna_parts)]
        return self.antenna_parts[0] if self.antenna_parts else np.zeros((0, 3))
