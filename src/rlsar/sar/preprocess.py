"""Preprocessing of thesis §3.2.2: target filter, synchronisation, gap clusters, unwrapping.

The output is, per tag, a set of *coherent groups*: runs of reads whose phases
can be summed coherently in one hologram (eq. 3.8). With ``combine =
"clusters"`` (the thesis) a group is a maximum-gap cluster of one channel,
unwrapped by eq. 3.7; with ``combine = "channels"`` a group is every read of
one channel, compared with the doubled phase when the reader is π-ambiguous
so that no unwrapping is needed.

A cluster does not end with a scan: the next scan starts where the antenna
stopped, so a group whose first read lies within the maximum gap of the
previous scan's last read of the same tag and channel *continues* that
cluster (its phase unwrapped onward from the cluster's last phase). The
caller passes the previous scan's :class:`ClusterTail` per key.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass

import numba
import numpy as np

from rlsar.config import SPEED_OF_LIGHT, Settings, TrackConfig
from rlsar.records import Feedback, Reads
from rlsar.sar.groups import ClusterTail, CoherentGroups, GroupKey

CHANNEL_RESOLUTION_HZ = 1e3  # reads within 1 kHz are on the same channel (readers report kHz)


@dataclass(frozen=True)
class PreparedScan:
    """A scan after preprocessing.

    Attributes:
        groups: coherent groups per target EPC that has any, of every size (the
            minimum read count is applied by the caller, since a cluster may
            still grow in the next scan).
        reads_per_tag: placed reads of each target EPC (before the gap filter).
        unplaced_reads: reads outside the feedback time span, dropped (eq. 3.5 cannot place them).
        seen: every EPC in the scan's placed reads.
        tails: the last read of the last group of each key, for the next scan.
    """

    groups: dict[str, CoherentGroups]
    reads_per_tag: dict[str, int]
    unplaced_reads: int
    seen: tuple[str, ...]
    tails: dict[GroupKey, ClusterTail]


def factorize(text: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``np.unique(text, return_inverse=True)`` for a numpy unicode array, about 3x faster.

    Strings are hashed to 64-bit integers, the integers made unique, and the
    result checked against the strings, so that a hash collision (never seen)
    falls back to the plain string sort instead of merging two EPCs.
    """
    width = text.dtype.itemsize // 4
    if text.dtype.kind != "U" or width == 0 or text.ndim != 1:
        return np.unique(text, return_inverse=True)
    codes = np.ascontiguousarray(text).view(np.uint32).reshape(text.shape[0], width)
    hashed = codes.astype(np.uint64) @ _HASH_POWERS[:width]
    _, first, inverse = np.unique(hashed, return_index=True, return_inverse=True)
    if not np.array_equal(codes, codes[first][inverse]):
        return np.unique(text, return_inverse=True)
    uniques = text[first]
    order = np.argsort(uniques)
    rank = np.empty_like(order)
    rank[order] = np.arange(order.shape[0])
    return uniques[order], rank[inverse]


_HASH_POWERS = np.uint64(0x9E3779B97F4A7C15) ** np.arange(1, 257, dtype=np.uint64)


def fold_phase(phase_rad: np.ndarray, period_rad: float) -> np.ndarray:
    """Reduce phases into [0, P): with P = π a reader's π flips vanish (Impinj's 0–2π)."""
    return np.mod(phase_rad, period_rad)


def synchronise(t: np.ndarray, feedback: Feedback) -> tuple[np.ndarray, np.ndarray]:
    """Antenna (x, y) at each read time by linear interpolation (thesis eq. 3.5).

    Returns:
        ``(xy, placed)``: positions of the placed reads, shape (k, 2) [m], and a
        boolean mask over ``t`` of the reads inside the feedback time span.
    """
    ft, fx, fy = feedback.t, feedback.x, feedback.y
    keep = np.ones(ft.shape[0], dtype=bool)
    keep[1:] = np.diff(ft) > 0  # repeated report times carry no new information
    ft, fx, fy = ft[keep], fx[keep], fy[keep]
    if ft.shape[0] < 2:
        return np.zeros((0, 2)), np.zeros(t.shape[0], dtype=bool)
    placed = (t >= ft[0]) & (t <= ft[-1])
    tp = t[placed]
    return np.column_stack([np.interp(tp, ft, fx), np.interp(tp, ft, fy)]), placed


UNWRAP_REFERENCE_READS = 4  # reads averaged into the predecessor of eq. 3.7


def unwrap_segments(phase_rad: np.ndarray, starts: np.ndarray, period_rad: float) -> np.ndarray:
    """Unwrap phase within each segment (thesis eq. 3.7 for P = π, the usual unwrap for 2π).

    A read whose phase differs from its predecessor by at least P/2 is taken
    as wrapped and moved by multiples of P. The predecessor is the mean of the
    last few unwrapped phases (``UNWRAP_REFERENCE_READS``) rather than the single
    previous read: with the thesis' distance noise (±0.015 m, ±0.58 rad at
    915 MHz) two consecutive reads differ by up to 1.15 rad before reader
    noise, close enough to π/2 that a single-read predecessor slips about once
    in a few thousand reads, flipping the sign of the rest of the cluster.
    Segments restart at the indices in ``starts`` (which must include 0 when
    ``phase_rad`` is non-empty).
    """
    if phase_rad.shape[0] == 0:
        return phase_rad.copy()
    is_start = np.zeros(phase_rad.shape[0], dtype=np.bool_)
    is_start[starts] = True
    return _unwrap(np.ascontiguousarray(phase_rad, dtype=np.float64), is_start, period_rad,
                   UNWRAP_REFERENCE_READS)


@numba.njit(cache=True)
def _unwrap(phase, is_start, period, k_ref):  # pragma: no cover - jitted
    out = np.empty_like(phase)
    ring = np.zeros(k_ref)
    count = 0
    for i in range(phase.shape[0]):
        if is_start[i]:
            out[i] = phase[i]
            count = 0
        else:
            m = min(count, k_ref)
            ref = 0.0
            for j in range(m):
                ref += ring[j]
            ref /= m
            out[i] = phase[i] + period * np.floor((ref - phase[i]) / period + 0.5)
        ring[count % k_ref] = out[i]
        count += 1
    return out


def gap_cluster_starts(
    xy: np.ndarray, key_change: np.ndarray, max_gap_m: np.ndarray
) -> np.ndarray:
    """Row indices where a new maximum-gap cluster begins (thesis §3.2.2).

    Rows are one channel's reads in time order, channels back to back; a
    cluster starts at every channel change and wherever consecutive reads lie
    farther apart than that row's ``max_gap_m`` (λ/8 of its channel).
    """
    n = xy.shape[0]
    if n == 0:
        return np.zeros(0, dtype=np.int64)
    new = key_change.copy()
    new[0] = True
    step = np.zeros(n)
    step[1:] = np.hypot(np.diff(xy[:, 0]), np.diff(xy[:, 1]))
    new |= step > max_gap_m
    return np.flatnonzero(new)


@dataclass(frozen=True)
class _SortedRows:
    """One scan's placed target reads, sorted by tag, antenna, channel and time."""

    epcs: np.ndarray  # target EPCs; tag index i is epcs[i]
    tag: np.ndarray  # tag index per row
    antenna: np.ndarray
    channel: np.ndarray  # channel number per row (frequency / CHANNEL_RESOLUTION_HZ)
    xy: np.ndarray  # antenna (x, y) per row [m], shape (n, 2)
    phase: np.ndarray  # folded phase [rad]
    wavelength: np.ndarray  # [m]
    key_change: np.ndarray  # True where (tag, antenna, channel) differs from the row before

    def __len__(self) -> int:
        return int(self.tag.shape[0])


@dataclass(frozen=True)
class _Segments:
    """Coherent segments of the sorted rows: rows starts[g] to ends[g] form group g."""

    starts: np.ndarray
    ends: np.ndarray
    compare: np.ndarray  # phase the hologram compares (unwrapped, or doubled) [rad]
    wavenumber: np.ndarray  # [rad/m] of eq. 3.8 per row
    max_gap: np.ndarray  # [m] the gap that still continues a segment, per row


def _placed_targets(
    reads: Reads, feedback: Feedback, targets: Iterable[str] | None
) -> tuple[Reads, np.ndarray, np.ndarray, np.ndarray, int, tuple[str, ...]]:
    """Target filter: the reads inside the feedback span (eq. 3.5) whose EPC is a target.

    Returns the kept reads, their positions, the target EPCs, each read's tag
    index into them, the number of reads outside the span and every EPC seen.
    """
    xy, placed = synchronise(reads.t, feedback)
    unplaced = int(len(reads) - placed.sum())
    r = reads.take(placed)
    if len(r) == 0:
        return r, xy, np.zeros(0, dtype=str), np.zeros(0, dtype=np.int64), unplaced, ()
    epcs, tag_index = factorize(r.epc)  # the one pass over the EPC strings
    seen = tuple(epcs.tolist())
    if targets is not None:
        wanted = set(targets)
        is_target = np.array([e in wanted for e in seen], dtype=bool)
        if not is_target.all():
            mask = is_target[tag_index]
            r, xy = r.take(mask), xy[mask]
            renumber = np.cumsum(is_target) - 1
            epcs, tag_index = epcs[is_target], renumber[tag_index[mask]]
    return r, xy, epcs, tag_index, unplaced, seen


def _sort_rows(r: Reads, xy: np.ndarray, epcs: np.ndarray, tag_index: np.ndarray,
               settings: Settings) -> _SortedRows:
    """Sort: by tag, antenna, channel and time, so every coherent group is contiguous."""
    phase = fold_phase(r.phase_rad, settings.radio.phase_period_rad)
    channel = np.round(r.frequency_hz / CHANNEL_RESOLUTION_HZ).astype(np.int64)
    order = np.lexsort((r.t, channel, r.antenna, tag_index))
    tag_s, ant_s, ch_s = tag_index[order], r.antenna[order], channel[order]
    key_change = np.zeros(order.shape[0], dtype=bool)
    key_change[1:] = (np.diff(tag_s) != 0) | (np.diff(ant_s) != 0) | (np.diff(ch_s) != 0)
    key_change[0] = True
    return _SortedRows(epcs, tag_s, ant_s, ch_s, xy[order], phase[order],
                       SPEED_OF_LIGHT / r.frequency_hz[order], key_change)


def _segment(rows: _SortedRows, settings: Settings) -> _Segments:
    """Clusters (λ/8 gaps, unwrapped by eq. 3.7) or whole channels (doubled phase, no unwrap)."""
    n, period, sar = len(rows), settings.radio.phase_period_rad, settings.sar
    if sar.combine == "clusters":
        max_gap = sar.max_gap_wavelengths * rows.wavelength
        starts = gap_cluster_starts(rows.xy, rows.key_change, max_gap)
        compare = unwrap_segments(rows.phase, starts, period)
        wavenumber = 4.0 * math.pi / rows.wavelength
    else:
        max_gap = np.full(n, np.inf)
        starts = np.flatnonzero(rows.key_change)
        doubled = settings.radio.phase_range == "pi"
        compare = 2.0 * rows.phase if doubled else rows.phase
        wavenumber = (8.0 if doubled else 4.0) * math.pi / rows.wavelength
    ends = np.append(starts[1:], n).astype(np.int64)
    return _Segments(starts, ends, compare, wavenumber, max_gap)


def _continue_tails(rows: _SortedRows, seg: _Segments, keys: list[GroupKey],
                    tails: Mapping[GroupKey, ClusterTail], settings: Settings) -> np.ndarray:
    """Tail continuation: which groups carry on an earlier scan's open cluster.

    A group continues its key's tail when its first read lies within the
    tail's gap; in clusters mode its phases are then shifted by whole periods
    to carry on the tail's unwrapping (``seg.compare`` is changed in place).
    """
    continues = np.zeros(seg.starts.shape[0], dtype=bool)
    period = settings.radio.phase_period_rad
    for g, a in enumerate(seg.starts):
        tail = tails.get(keys[g]) if rows.key_change[a] else None
        if tail is None:
            continue
        gap = math.hypot(rows.xy[a, 0] - tail.xy[0], rows.xy[a, 1] - tail.xy[1])
        if gap <= seg.max_gap[a]:
            continues[g] = True
            if settings.sar.combine == "clusters":  # unwrap onward from the cluster's last phase
                shift = period * round((tail.phase_rad - seg.compare[a]) / period)
                seg.compare[a:seg.ends[g]] += shift
    return continues


def _tag_groups(rows: _SortedRows, seg: _Segments, keys: list[GroupKey], continues: np.ndarray,
                track: TrackConfig) -> dict[str, CoherentGroups]:
    """Per-tag groups: each tag's coherent segments as one block of rows.

    The antenna positions are the phase centre's: the carriage's reported (x, y) at
    ``antenna_z``, moved by ``track.antenna_offset_m``.
    """
    dx, dy, dz = track.antenna_offset_m
    positions = np.column_stack([rows.xy, np.full(len(rows), track.antenna_z + dz)])
    if dx or dy:
        positions[:, 0] += dx
        positions[:, 1] += dy
    groups: dict[str, CoherentGroups] = {}
    group_tag = rows.tag[seg.starts]
    for ti in np.unique(group_tag):
        sel = np.flatnonzero(group_tag == ti)
        a, b = int(seg.starts[sel[0]]), int(seg.ends[sel[-1]])  # a tag's groups are contiguous
        offsets = np.concatenate([seg.starts[sel] - a, [b - a]]).astype(np.int64)
        groups[str(rows.epcs[ti])] = CoherentGroups(
            positions[a:b], seg.compare[a:b], seg.wavenumber[a:b], offsets,
            tuple(keys[g] for g in sel), continues[sel],
        )
    return groups


def _open_tails(rows: _SortedRows, seg: _Segments, keys: list[GroupKey]) -> dict[GroupKey, ClusterTail]:
    """The last read of every key: where its cluster may go on in the next scan."""
    last = np.flatnonzero(np.append(rows.key_change[1:], True))
    group = (np.searchsorted(seg.starts, last, side="right") - 1).tolist()
    xy, compare, gap = rows.xy[last].tolist(), seg.compare[last].tolist(), seg.max_gap[last].tolist()
    return {keys[g]: ClusterTail((p[0], p[1]), c, m)
            for g, p, c, m in zip(group, xy, compare, gap, strict=True)}


def prepare(
    reads: Reads,
    feedback: Feedback,
    settings: Settings,
    targets: Iterable[str] | None = None,
    tails: Mapping[GroupKey, ClusterTail] | None = None,
) -> PreparedScan:
    """Run the whole §3.2.2 preprocessing on one scan (the steps of docs/pipeline.md).

    Args:
        reads: the scan's reads Λ (eq. 3.3).
        feedback: the scan's position reports Ω (eq. 3.2).
        settings: the run's settings (radio, sar, track).
        targets: the target set S_t; ``None`` takes every EPC seen.
        tails: open clusters of earlier scans, which this scan's reads may continue.
    """
    r, xy, epcs, tag_index, unplaced, seen = _placed_targets(reads, feedback, targets)
    if len(r) == 0:
        return PreparedScan({}, {}, unplaced, seen, {})
    counts = np.bincount(tag_index, minlength=len(epcs))
    reads_per_tag = {str(e): int(c) for e, c in zip(epcs, counts, strict=True)}
    rows = _sort_rows(r, xy, epcs, tag_index, settings)
    seg = _segment(rows, settings)
    keys = [(str(rows.epcs[rows.tag[a]]), int(rows.antenna[a]), int(rows.channel[a]))
            for a in seg.starts]
    continues = _continue_tails(rows, seg, keys, tails or {}, settings)
    groups = _tag_groups(rows, seg, keys, continues, settings.track)
    return PreparedScan(groups, reads_per_tag, unplaced, seen, _open_tails(rows, seg, keys))
