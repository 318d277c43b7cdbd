"""Coherent groups: the runs of reads one hologram sums coherently (thesis eq. 3.8).

:mod:`~rlsar.sar.preprocess` makes them from a scan; :mod:`~rlsar.sar.hologram`
turns them into holograms; a :class:`ClusterTail` carries an open cluster
from one scan to the next.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

GroupKey = tuple[str, int, int]  # (EPC, reader antenna port, channel in kHz)


@dataclass(frozen=True)
class ClusterTail:
    """The last read of a cluster, which a later scan may continue.

    Attributes:
        xy: antenna (x, y) of that read [m].
        phase_rad: its compared phase (unwrapped) [rad].
        max_gap_m: the gap beyond which a new read starts a new cluster [m].
    """

    xy: tuple[float, float]
    phase_rad: float
    max_gap_m: float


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
        keys: the (EPC, antenna, channel) of each group.
        continues: whether group g continues the open cluster of its key, shape (G,).
        amplitude: weight of each row in eq. 3.8, shape (n,); ``None`` means one
            per read. Rows that stand for several reads (:func:`rlsar.sar.hologram.bin_reads`)
            carry the magnitude of their reads' phasor sum.
    """

    positions: np.ndarray
    phase_rad: np.ndarray
    wavenumber: np.ndarray
    offsets: np.ndarray
    keys: tuple[GroupKey, ...] = ()
    continues: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=bool))
    amplitude: np.ndarray | None = None

    def weights(self) -> np.ndarray:
        """The row weights of eq. 3.8: ``amplitude``, or ones."""
        return np.ones(self.n_reads) if self.amplitude is None else self.amplitude

    @property
    def n_groups(self) -> int:
        """Number of coherent groups."""
        return int(self.offsets.shape[0] - 1)

    @property
    def n_reads(self) -> int:
        """Number of reads in all groups."""
        return int(self.phase_rad.shape[0])

    @property
    def sizes(self) -> np.ndarray:
        """Reads in each group, shape (G,)."""
        return np.diff(self.offsets)

    def subset(self, g0: int, g1: int) -> CoherentGroups:
        """Groups g0 … g1 − 1 alone."""
        a, b = int(self.offsets[g0]), int(self.offsets[g1])
        amp = None if self.amplitude is None else self.amplitude[a:b]
        return CoherentGroups(self.positions[a:b], self.phase_rad[a:b], self.wavenumber[a:b],
                              self.offsets[g0:g1 + 1] - a, self.keys[g0:g1],
                              self.continues[g0:g1], amp)

    @staticmethod
    def from_row_ranges(runs: list[list[RowRange]]) -> CoherentGroups:
        """One group per run, holding the rows of that run's ranges in order."""
        pos: list[np.ndarray] = []
        phase: list[np.ndarray] = []
        k: list[np.ndarray] = []
        weight: list[np.ndarray] = []
        lengths = []
        plain = all(table.amplitude is None for run in runs for table, _, _ in run)
        for run in runs:
            n = 0
            for table, a, b in run:
                pos.append(table.positions[a:b])
                phase.append(table.phase_rad[a:b])
                k.append(table.wavenumber[a:b])
                if not plain:
                    weight.append(table.weights()[a:b])
                n += b - a
            lengths.append(n)
        if not pos:
            return CoherentGroups.empty()
        offsets = np.zeros(len(runs) + 1, dtype=np.int64)
        np.cumsum(lengths, out=offsets[1:])
        amplitude = None if plain else np.concatenate(weight)
        return CoherentGroups(np.concatenate(pos), np.concatenate(phase), np.concatenate(k),
                              offsets, continues=np.zeros(len(runs), dtype=bool),
                              amplitude=amplitude)

    @classmethod
    def empty(cls) -> CoherentGroups:
        """No groups at all."""
        return cls(np.zeros((0, 3)), np.zeros(0), np.zeros(0), np.zeros(1, dtype=np.int64))


RowRange = tuple[CoherentGroups, int, int]  # rows a:b of one table
