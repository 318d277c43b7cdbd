"""Preprocessing of thesis §3.2.2: target filter, synchronisation, gap clusters, unwrapping.

The output is, per tag, a set of *coherent groups*: runs of reads whose phases
can be summed coherently in one hologram (eq. 3.8). With ``combine =
"clusters"`` (the thesis) a group is a maximum-gap cluster of one channel,
unwrapped by eq. 3.7; with ``combine = "channels"`` a group is every read of
one channel, compared with the doubled phase when the reader is π-ambiguous
so that no unwrapping is needed.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from rlsar.config import SPEED_OF_LIGHT, Settings
from rlsar.records import Feedback, Reads

CHANNEL_RESOLUTION_HZ = 1e3  # reads within 1 kHz are on the same channel (readers report kHz)


@dataclass(frozen=True)
class CoherentGroups:
    """One tag's coherent groups, stored back to back.

    Attributes:
        positions: antenna position of each read, shape (n, 3) [m], world frame.
        phase_rad: the phase each read is compared with in eq. 3.8 [rad]
            (unwrapped, or doubled in channel mode).
        wavenumber: phase per metre of one-way distance, 4π/λ (or 8π/λ when the
            phase is doubled) [rad/m], shape (n,).
        offsets: group g holds rows ``offsets[g]:offsets[g + 1]``, shape (G + 1,).
    """

    positions: np.ndarray
    phase_rad: np.ndarray
    wavenumber: np.ndarray
    offsets: np.ndarray

    @property
    def n_groups(self) -> int:
        """Number of coherent groups."""
        return int(self.offsets.shape[0] - 1)

    @property
    def n_reads(self) -> int:
        """Number of reads in all groups."""
        return int(self.phase_rad.shape[0])

    @classmethod
    def empty(cls) -> CoherentGroups:
        """No groups at all."""
        return cls(np.zeros((0, 3)), np.zeros(0), np.zeros(0), np.zeros(1, dtype=np.int64))


@dataclass(frozen=True)
class PreparedScan:
    """A scan after preprocessing.

    Attributes:
        groups: coherent groups per target EPC that has any.
        reads_per_tag: placed reads of each target EPC (before the gap filter).
        unplaced_reads: reads outside the feedback time span, dropped (eq. 3.5 cannot place them).
        seen: every EPC in the scan's placed reads.
    """

    groups: dict[str, CoherentGroups]
    reads_per_tag: dict[str, int]
    unplaced_reads: int
    seen: tuple[str, ...]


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


def unwrap_segments(phase_rad: np.ndarray, starts: np.ndarray, period_rad: float) -> np.ndarray:
    """Unwrap phase within each segment (thesis eq. 3.7 for P = π, the usual 2π unwrap for 2π).

    A step of at least P/2 between consecutive reads is taken as a wrap and
    undone by adding or subtracting multiples of P; segments restart at the
    indices in ``starts`` (which must include 0 when ``phase_rad`` is non-empty).
    """
    n = phase_rad.shape[0]
    if n == 0:
        return phase_rad.copy()
    step = np.zeros(n)
    step[1:] = np.diff(phase_rad)
    jumps = np.sign(step) * np.floor(np.abs(step) / period_rad + 0.5)
    jumps[starts] = 0.0
    correction = np.cumsum(jumps)
    segment = np.cumsum(np.isin(np.arange(n), starts)) - 1
    correction -= correction[starts][segment]
    return phase_rad - period_rad * correction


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


def prepare(
    reads: Reads,
    feedback: Feedback,
    settings: Settings,
    targets: Iterable[str] | None = None,
) -> PreparedScan:
    """Run the whole §3.2.2 preprocessing on one scan.

    Args:
        reads: the scan's reads Λ (eq. 3.3).
        feedback: the scan's position reports Ω (eq. 3.2).
        settings: the run's settings (radio, sar, track).
        targets: the target set S_t; ``None`` takes every EPC seen.
    """
    xy, placed = synchronise(reads.t, feedback)
    unplaced = int(len(reads) - placed.sum())
    r = reads.take(placed)
    seen = tuple(np.unique(r.epc).tolist()) if len(r) else ()
    wanted = set(seen) if targets is None else set(targets)
    if len(r) and targets is not None:
        mask = np.isin(r.epc, list(wanted))
        r, xy = r.take(mask), xy[mask]
    epcs, tag_index = np.unique(r.epc, return_inverse=True) if len(r) else ([], np.zeros(0, int))
    counts = np.bincount(tag_index, minlength=len(epcs)) if len(r) else np.zeros(0, int)
    reads_per_tag = {str(e): int(c) for e, c in zip(epcs, counts, strict=True)}

    period = settings.radio.phase_period_rad
    phase = fold_phase(r.phase_rad, period)
    channel = np.round(r.frequency_hz / CHANNEL_RESOLUTION_HZ).astype(np.int64)
    order = np.lexsort((r.t, channel, r.antenna, tag_index))
    tag_s, ant_s, ch_s = tag_index[order], r.antenna[order], channel[order]
    xy_s, phase_s = xy[order], phase[order]
    wavelength = SPEED_OF_LIGHT / r.frequency_hz[order]
    n = order.shape[0]
    key_change = np.zeros(n, dtype=bool)
    if n:
        key_change[1:] = (np.diff(tag_s) != 0) | (np.diff(ant_s) != 0) | (np.diff(ch_s) != 0)
        key_change[0] = True

    sar = settings.sar
    if sar.combine == "clusters":
        starts = gap_cluster_starts(xy_s, key_change, sar.max_gap_wavelengths * wavelength)
        compare = unwrap_segments(phase_s, starts, period)
        wavenumber = 4.0 * math.pi / wavelength
    else:
        starts = np.flatnonzero(key_change)
        doubled = settings.radio.phase_range == "pi"
        compare = 2.0 * phase_s if doubled else phase_s
        wavenumber = (8.0 if doubled else 4.0) * math.pi / wavelength

    ends = np.append(starts[1:], n).astype(np.int64)
    sizes = ends - starts
    keep = sizes >= sar.min_cluster_reads
    positions = np.column_stack([xy_s, np.full(n, settings.track.antenna_z)])
    groups: dict[str, CoherentGroups] = {}
    group_tag = tag_s[starts[keep]] if n else np.zeros(0, int)
    for ti in np.unique(group_tag):
        sel = keep & (tag_s[starts] == ti)
        s, e = starts[sel], ends[sel]
        rows = np.concatenate([np.arange(a, b) for a, b in zip(s, e, strict=True)])
        offsets = np.concatenate([[0], np.cumsum(e - s)]).astype(np.int64)
        groups[str(epcs[ti])] = CoherentGroups(
            positions[rows], compare[rows], wavenumber[rows], offsets
        )
    return PreparedScan(groups, reads_per_tag, unplaced, seen)
