"""Incremental per-tag localization: preprocessing, holograms, estimates (thesis §3.2).

A :class:`Localizer` keeps, for each target tag, its global hologram P_m of
eq. 3.9 and the antenna positions of the reads it used. Each call to
:meth:`Localizer.update` preprocesses one scan, adds each new coherent
group's hologram weighted by its own maximum, and re-estimates only the tags
that received reads: nothing is recomputed from the start of the session.

Clusters that may continue into the next scan stay *open*: the localizer
keeps their complex sum S (eq. 3.8) and read count, and when new reads extend
one, its old weighted hologram is taken out of P_m and the new one put in,
so the result equals clustering the whole session at once. Memory per tag is
one float64 hologram (8 B × voxels) plus, per open cluster, its complex sum
(8 B × voxels, single precision as the kernel sums it; its share of P_m is
recomputed from it), plus 24 B per used read for the DoP. The refinement's
fine-grid sums are a cache: a tag keeps its own while they fit its share of
``[sar] refine_cache_mb`` (the budget over the open targets), else they are
summed again from its kept reads. The rule looks at no other tag's sums, so
a session split over processes caches the same tags (:mod:`rlsar.fanout`).
"""

from __future__ import annotations

import copy
import math
from collections.abc import Iterable, Mapping

import numpy as np

from rlsar.config import SPEED_OF_LIGHT, Settings
from rlsar.records import ScanLog
from rlsar.sar.confidence import (
    LINE_WAVELENGTHS,
    confidence_interval,
    dilution_of_precision,
    is_converged,
    lobe_centroid,
    on_a_line,
    region_sizes,
    rival_lobes,
    rival_reach,
    voxel_box,
)
from rlsar.sar.estimate import TagEstimate
from rlsar.sar.floor_rival import FloorRival
from rlsar.sar.groups import ClusterTail, CoherentGroups, GroupKey
from rlsar.sar.hologram import (
    KERNELS,
    VoxelGrid,
    bin_reads,
    floor_kernel,
    grow_cluster,
)
from rlsar.sar.jackknife import jackknife_axes, peak_spread
from rlsar.sar.offsets import ChannelKey, OffsetTable, fit_offsets, given_offsets
from rlsar.sar.preprocess import prepare
from rlsar.sar.refine import Refined, Refiner
from rlsar.sar.tag_state import ClusterState, TagState, read_zone

BATCH_BYTES = 32 * 2**20  # [B] complex group sums held at once
# S of eq. 3.8 is kept as the fast kernel sums it: single precision (about 1e-5 rad of phase per
# term against 0.087 rad of reader noise), half the bytes of complex128
SUM_DTYPE = np.complex64
_NO_SUM = np.zeros(0, dtype=SUM_DTYPE)  # no new reads to add to a cluster's sum (never read)


class Localizer:
    """Per-tag SAR localization that grows scan by scan (thesis §3.2.2–§3.2.4).

    Args:
        settings: the run's settings (region, grid, radio, sar, convergence).
        targets: the target set S_t (eq. 3.4); ``None`` makes every EPC seen a target.
    """

    def __init__(self, settings: Settings, targets: Iterable[str] | None = None) -> None:
        self.settings = settings
        self.grid = VoxelGrid.from_settings(settings.region, settings.grid)
        self._kernel = floor_kernel(KERNELS[settings.sar.kernel], settings)
        self._bin_m = settings.sar.bin_wavelengths * SPEED_OF_LIGHT / settings.radio.frequency_hz
        self._refiner = Refiner(settings, self._kernel, self._bin_m)
        rival = settings.sar.region_floor_reflection  # the floor the site may have (floor_rival)
        self._floor_rival = FloorRival(settings, self._bin_m) if rival else None
        self._line_m = LINE_WAVELENGTHS * SPEED_OF_LIGHT / settings.radio.frequency_hz
        self._fixed_targets = targets is not None
        self._tags: dict[str, TagState] = {}
        self._tails: dict[GroupKey, ClusterTail] = {}
        self.unplaced_reads = 0
        self._plain_mode = "channels" if settings.sar.combine == "coherent" else settings.sar.combine
        self.offsets = OffsetTable({}, 0.0, 0)  # the channel offsets of combine = "coherent"
        self._phasors_changed = False  # a tag's channel sums changed since the last fit
        self._table_ports: set[int] = set()  # antenna ports the given table was made for
        self._table_version = 0
        # targets sharing [sar] refine_cache_mb (None: this localizer's own open targets); a
        # fanned-out session's shards are told the whole session's count
        self.cache_sharers: int | None = None
        self._sharers = 1  # the count in force for this estimates() call
        for epc in targets or ():
            self._state(epc)

    def add_targets(self, epcs: Iterable[str]) -> None:
        """Make EPCs targets before any read of theirs, in this order (after those it has)."""
        for epc in epcs:
            self._state(epc)

    def _state(self, epc: str) -> TagState:
        state = self._tags.get(epc)
        if state is None:
            state = TagState(np.zeros(0))  # its zone and hologram come with its first reads
            self._tags[epc] = state
        return state

    def update(self, log: ScanLog) -> list[TagEstimate]:
        """Add one scan's reads and return every target's estimate."""
        targets = None
        if self._fixed_targets or any(s.frozen for s in self._tags.values()):
            targets = [epc for epc, s in self._tags.items() if not s.frozen]
            if not self._fixed_targets:  # new EPCs still become targets
                targets += sorted(set(log.reads.epc.tolist()) - set(self._tags))
        prepared = prepare(log.reads, log.feedback, self.settings, targets, self._tails)
        self.unplaced_reads += prepared.unplaced_reads
        for epc, count in prepared.reads_per_tag.items():
            state = self._state(epc)
            state.reads += count
            state.estimate = None
            state.coherent = None
        for epc, groups in prepared.groups.items():
            self._add_groups(self._state(epc), groups)
        self._tails.update(prepared.tails)
        self._close_far_clusters(log)
        return self.estimates()

    def _add_groups(self, state: TagState, groups: CoherentGroups) -> None:
        """Fold new groups into their clusters and the global hologram (eq. 3.9).

        Groups go through the kernel in batches whose complex sums stay under
        ``BATCH_BYTES``, so a fine grid does not need (groups × voxels) memory at once.
        """
        if state.zone is None:
            state.zone = read_zone(self.grid, groups.positions, self.settings.sar.read_range_m)
            state.hologram = np.zeros(state.zone.grid.size)
        per_group = np.dtype(SUM_DTYPE).itemsize * state.zone.grid.size
        batch = max(1, BATCH_BYTES // per_group)
        points = state.zone.grid.points()
        for g0 in range(0, groups.n_groups, batch):
            self._add_batch(state, groups.subset(g0, min(groups.n_groups, g0 + batch)), points)

    def _add_batch(self, state: TagState, groups: CoherentGroups, points: np.ndarray) -> None:
        sums = np.asarray(self._kernel(points, bin_reads(groups, self._bin_m)), dtype=SUM_DTYPE)
        minimum = self.settings.sar.min_cluster_reads
        refine = self.settings.sar.refine
        offsets = groups.offsets.tolist()
        continues = groups.continues.tolist()
        ended: list[ClusterState] = []
        for g, key in enumerate(groups.keys):
            a, b = offsets[g], offsets[g + 1]
            cluster = state.open.get(key) if continues[g] else None
            if cluster is None:
                previous = state.open.get(key)
                if previous is not None:  # this key's open cluster ends where the new one starts
                    ended.append(previous)
                # below the minimum a cluster keeps its reads, not a voxel-sized sum: a store's
                # tags hear most channels a few times only
                total = sums[g].copy() if b - a >= minimum else None
                cluster = ClusterState(total, b - a, [groups.positions[a:b]], key=key)
                cluster.parts.append((groups, a, b))
                state.open[key] = cluster
                if refine:
                    state.refine_clusters.append(cluster)
                if cluster.n >= minimum:
                    self._count(state, cluster, None)
            else:
                cluster.n += b - a
                cluster.pending.append(groups.positions[a:b])
                cluster.parts.append((groups, a, b))
                if cluster.counted:
                    self._count(state, cluster, sums[g])
                elif cluster.n >= minimum:  # its sum, part by part as the scans binned them
                    runs = [[part] for part in cluster.parts]
                    cluster.total = np.asarray(self._kernel(
                        points, bin_reads(CoherentGroups.from_row_ranges(runs), self._bin_m)),
                        dtype=SUM_DTYPE).sum(axis=0)
                    self._count(state, cluster, None)
            if cluster.counted and not refine:
                cluster.parts = []  # only the refinement reads them again
        for c in ended:  # after counting: a cluster may end in the batch that counted it
            c.close()

    @staticmethod
    def _count(state: TagState, c: ClusterState, new_sum: np.ndarray | None) -> None:
        """Put a cluster at or above the minimum read count into P_m, or update it (eq. 3.8-3.9).

        ``new_sum`` holds the new reads' S when they have not been added to
        the cluster's sum yet (then its old share is taken out first).
        """
        assert c.total is not None
        c.weight, c.scale = grow_cluster(c.total, _NO_SUM if new_sum is None else new_sum,
                                         new_sum is not None, c.n, state.hologram, c.scale,
                                         c.counted)
        c.counted = True
        state.antenna_parts.extend(c.pending)
        c.pending = []

    def _close_far_clusters(self, log: ScanLog) -> None:
        """Forget open clusters the antenna has left: no later read can continue them."""
        if len(log.feedback) == 0:
            return
        end = (float(log.feedback.x[-1]), float(log.feedback.y[-1]))
        for key, tail in list(self._tails.items()):
            if math.hypot(end[0] - tail.xy[0], end[1] - tail.xy[1]) > tail.max_gap_m:
                del self._tails[key]
                state = self._tags.get(key[0])
                if state is not None and key in state.open:
                    state.open.pop(key).close()

    def fork(self, *, detached: bool = False) -> Localizer:
        """An independent copy, as ``copy.deepcopy`` would give, that shares what never changes.

        The grid, the settings, kept reads and frozen tags are shared; holograms,
        open clusters' sums and the lists that grow are copied. ``detached``
        closes every open cluster in the copy (their shares of P_m stay), so that
        reads from another source, e.g. a model of the scene, start clusters of
        their own and never sum coherently with the real ones; nothing
        voxel-sized is copied then but the holograms.
        """
        twin = copy.copy(self)
        twin._tags = {epc: state.fork(detached) for epc, state in self._tags.items()}
        twin._tails = {} if detached else dict(self._tails)
        return twin

    def freeze(self, epc: str) -> None:
        """Stop updating a tag (it is localized): its estimate stays as it is, at no further cost."""
        state = self._state(epc)
        state.frozen = True
        state.open.clear()
        state.refine_clusters.clear()

    def estimates(self) -> list[TagEstimate]:
        """Every target's current estimate, in target order.

        With ``[sar] combine = "coherent"`` each tag's channels are first
        localized apart (as ``channels``), the channel offsets are fitted from
        every tag's sums (:func:`rlsar.sar.offsets.fit_offsets`), and where the
        table is usable each tag is localized again with all its reads in one
        coherent sum (``TagEstimate.combine`` says which).
        """
        self._sharers = self.cache_sharers or sum(not s.frozen for s in self._tags.values())
        plain = [self._estimate(epc, state) for epc, state in self._tags.items()]
        if self.settings.sar.combine != "coherent":
            return plain
        reader = self.settings.reader
        if reader.channel_offsets_rad:  # a calibrated rig's table: nothing to fit
            ports = {c.key[1] for s in self._tags.values() for c in s.refine_clusters
                     if c.key is not None}
            if not ports <= self._table_ports:
                self._table_ports = self._table_ports | ports  # a new set: forks share the old one
                doubled = self.settings.radio.phase_range == "pi"
                self.offsets = given_offsets(reader.channels_khz, reader.channel_offsets_rad,
                                             2 if doubled else 1, self._table_ports)
                self._table_version += 1
        elif self._phasors_changed:
            self._phasors_changed = False
            self.offsets = fit_offsets({epc: s.phasors for epc, s in self._tags.items()
                                        if s.phasors})
            self._table_version += 1
        out = []
        for (epc, state), est in zip(self._tags.items(), plain, strict=True):
            if state.frozen:
                out.append(state.result())  # as it was when it met eq. 3.13
                continue
            if not self.offsets.usable or est.position is None:
                state.coherent = None  # what it reports now is its channel-mode estimate
                out.append(est)
                continue
            if state.coherent is None or state.coherent[0] != self._table_version:
                refined = self._refine(state, state.candidates, self.offsets.rotation)
                if refined.lobes is None:  # no channel of this tag has an offset
                    state.coherent = (self._table_version, est)
                else:
                    state.coherent = (self._table_version, self._finish(
                        epc, state, refined, "coherent", self.offsets.rotation))
            out.append(state.coherent[1])
        return out

    def nbytes(self) -> int:
        """Bytes held in arrays: holograms, open clusters' sums, kept reads, antenna positions."""
        total = 0
        for state in self._tags.values():
            total += state.hologram.nbytes + sum(a.nbytes for a in state.antenna_parts)
            clusters = {id(c): c for c in (*state.open.values(), *state.refine_clusters)}
            for c in clusters.values():
                total += 0 if c.total is None else c.total.nbytes
                total += sum(p.nbytes for p in c.pending)
                total += sum(f.nbytes for f, _ in c.fine.values())
                total += sum(b - a for _, a, b in c.parts) * 40  # position, phase, wavenumber
        return total

    def hologram(self, epc: str) -> np.ndarray:
        """The global hologram P_m of a tag (eq. 3.9), shaped like the grid."""
        state = self._tags[epc]
        whole = np.zeros(self.grid.shape)  # zero outside the tag's read zone
        if state.zone is not None:
            whole[state.zone.zone] = state.hologram.reshape(state.zone.grid.shape)
        return whole

    def antenna_positions(self, epc: str) -> np.ndarray:
        """Antenna positions of the reads a tag's hologram used, shape (k, 3) [m]."""
        return self._tags[epc].antenna_xyz()

    def _estimate(self, epc: str, state: TagState) -> TagEstimate:
        if state.estimate is not None:
            return state.estimate
        if state.antenna_xyz().shape[0] == 0:
            inf3 = (np.inf, np.inf, np.inf)
            est = TagEstimate(epc, None, inf3, np.inf, False, state.reads, 0, inf3, self._plain_mode)
        else:
            peak = state.zone.peak(state.hologram)  # eq. 3.10
            refined = Refined(state.zone.grid.point(peak), None)
            if self.settings.sar.refine:
                state.candidates = self._refiner.candidates(state.hologram, state.zone, peak)
                refined = self._refine(state, state.candidates)
            est = self._finish(epc, state, refined, self._plain_mode)
        state.estimate = est
        return est

    def _finish(self, epc: str, state: TagState, refined: Refined, mode: str,
                rotation: Mapping[ChannelKey, complex] | None = None) -> TagEstimate:
        """The estimate at the (refined) peak: interval, region, DoP and eq. 3.13 (thesis §3.2.4).

        With ``[sar] region_jackknife_blocks``, a region within the size bounds of
        eq. 3.13 is widened where the peak's jackknife spread says more
        (:mod:`rlsar.sar.jackknife`), and then to the peak over a reflecting floor
        (``region_floor_reflection``, :mod:`rlsar.sar.floor_rival`); a region
        already past them is left as it is (the tag stays open either way), which
        spares those sums.
        """
        position, lobes = refined.position, refined.lobes
        sar = self.settings.sar
        antenna = state.antenna_xyz()
        interval = confidence_interval(state.hologram, state.zone.grid, sar.interval_ratio)
        g = self.settings.grid
        if sar.region_box == "lobes" and lobes is not None:
            half_box = lobes
        else:
            half_box = voxel_box(state.hologram, state.zone.grid, sar.region_ratio, position,
                                 (g.dx, g.dy, g.dz))
        region = region_sizes(half_box, sar, refined.coherence)
        criteria = self.settings.convergence
        spread = (0.0, 0.0, 0.0)
        if (sar.region_jackknife_blocks or self._floor_rival) and lobes is not None \
                and is_converged(region, 0.0, criteria):
            counted = [c for c in state.refine_clusters if c.counted
                       and (rotation is None or (c.key is not None and c.key[1:] in rotation))]
            parts, keys = [c.parts for c in counted], [c.key for c in counted]
            weights = [c.weight for c in counted]
            if sar.region_jackknife_blocks:
                spread = peak_spread(jackknife_axes(self.settings, position), parts, keys, weights,
                                     sar.region_jackknife_blocks, self._kernel, self._bin_m, rotation)
                region = region_sizes(half_box, sar, refined.coherence, spread)
            if self._floor_rival is not None and is_converged(region, 0.0, criteria):
                region = self._floor_rival.widen(region, position, parts, keys, weights, rotation)
        if sar.region_rival_ratio and on_a_line(antenna, self._line_m):
            rivals, heights = rival_lobes(state.hologram, state.zone.grid, sar.region_rival_ratio,
                                          position, state.zone.edge)
            peak = position
            if sar.rival_centroid_power:
                position = lobe_centroid(peak, rivals, heights, sar.rival_centroid_power)
            reach = rival_reach(np.vstack([rivals, peak]), position)
            region = (max(region[0], 2 * reach[0]), max(region[1], 2 * reach[1]),
                      max(region[2], 2 * reach[2]))
        dop = dilution_of_precision(antenna, position)
        box = region if criteria.box == "region" else interval
        return TagEstimate(
            epc, (float(position[0]), float(position[1]), float(position[2])),
            interval, dop, is_converged(box, dop, criteria), state.reads,
            int(antenna.shape[0]), region, mode, refined.coherence,
            tuple(float(v) for v in half_box), spread,
        )

    def _refine(self, state: TagState, centres: list[np.ndarray],
                rotation: Mapping[ChannelKey, complex] | None = None) -> Refined:
        """The refined peak and lobe box of a tag (:meth:`rlsar.sar.refine.Refiner.refine`).

        Without a ``rotation``, in coherent mode, each channel's sum at the peak
        is kept (``state.phasors``) for the offset fit.
        """
        keep = rotation is None and self.settings.sar.combine == "coherent"
        refined = self._refiner.refine(state.refine_clusters, centres, rotation, keep)
        if state.fine_bytes() > self.settings.sar.refine_cache_mb * 2**20 / max(1, self._sharers):
            for c in state.refine_clusters:  # past its share of the cache: summed again next time
                c.fine.clear()
        if refined.phasors is not None:
            state.phasors = refined.phasors
            self._phasors_changed = True
        return refined
