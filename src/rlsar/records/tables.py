"""The reads and feedback tables (thesis eq. 3.2–3.3) as numpy columns.

Their CSV and Parquet files are :mod:`rlsar.records.table_files`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

MAX_EPC_CHARS = 124  # [hex characters] an EPC has at most 496 bits
READ_COLUMNS = ("t", "epc", "rssi_dbm", "phase_rad", "frequency_hz")
UHF_RFID_HZ = (840e6, 960e6)  # [Hz] every UHF RFID band (China 840–845 MHz … Japan 916–921 MHz)
FEEDBACK_COLUMNS = ("t", "x", "y")


@dataclass(frozen=True)
class Reads:
    """Tag reads, one row each (thesis eq. 3.3); all arrays have one length.

    Attributes:
        t: read time [s, Unix], float64.
        epc: tag EPC, hex text, numpy unicode array.
        rssi_dbm: received signal strength [dBm], float64.
        phase_rad: reported phase [rad] in [0, P) (the phase convention of docs/formats.md), float64.
        frequency_hz: carrier of this read [Hz], float64.
        antenna: reader antenna port, int64.
    """

    t: np.ndarray
    epc: np.ndarray
    rssi_dbm: np.ndarray
    phase_rad: np.ndarray
    frequency_hz: np.ndarray
    antenna: np.ndarray

    def __len__(self) -> int:
        return int(self.t.shape[0])

    @classmethod
    def empty(cls) -> Reads:
        """A table with no rows."""
        f = np.zeros(0)
        return cls(f, np.zeros(0, dtype="<U1"), f, f, f, np.zeros(0, dtype=np.int64))

    @classmethod
    def from_columns(
        cls,
        t: Any,
        epc: Any,
        rssi_dbm: Any,
        phase_rad: Any,
        frequency_hz: Any,
        antenna: Any = None,
    ) -> Reads:
        """Build from array-likes, fixing dtypes (antenna defaults to port 1)."""
        t = np.asarray(t, dtype=np.float64)
        ant = np.ones(t.shape[0], np.int64) if antenna is None else np.asarray(antenna, np.int64)
        epc_arr = np.asarray(epc, dtype=str) if len(t) else np.zeros(0, dtype="<U1")
        return cls(
            t,
            epc_arr,
            np.asarray(rssi_dbm, dtype=np.float64),
            np.asarray(phase_rad, dtype=np.float64),
            np.asarray(frequency_hz, dtype=np.float64),
            ant,
        )

    def drop_duplicates(self) -> tuple[Reads, int]:
        """The rows with exact repeats of an earlier row removed (order kept), and how many went.

        A repeated row is one read delivered twice (a retried report, a file
        appended twice); counted twice it would shrink DoP by 1/√2.
        """
        if len(self) < 2:
            return self, 0
        order = np.argsort(self.t, kind="stable")  # a repeat has its original's time: only
        ts = self.t[order]  # rows whose time another row shares need comparing whole
        tie = ts[1:] == ts[:-1]
        if not tie.any():
            return self, 0
        shared = np.zeros(len(self), dtype=bool)
        shared[order[1:][tie]] = True
        shared[order[:-1][tie]] = True
        rows = np.flatnonzero(shared)
        repeats, dropped = self.take(rows)._drop_repeats()
        if not dropped:
            return self, 0
        repeat = np.zeros(len(self), dtype=bool)
        repeat[rows[repeats]] = True
        return self.take(~repeat), dropped

    def _drop_repeats(self) -> tuple[np.ndarray, int]:
        """Which rows repeat an earlier row (a mask), by a sort on every column, and how many."""
        _, epc_code = np.unique(self.epc, return_inverse=True)
        columns = (self.antenna, self.frequency_hz, self.phase_rad, self.rssi_dbm, epc_code, self.t)
        order = np.lexsort(columns)
        same = np.ones(len(self) - 1, dtype=bool)
        for c in columns:
            s = c[order]
            same &= s[1:] == s[:-1]
        repeat = np.zeros(len(self), dtype=bool)
        repeat[order[1:][same]] = True  # the later of two equal rows (lexsort is stable)
        return repeat, int(repeat.sum())

    def take(self, index: np.ndarray) -> Reads:
        """The rows selected by a boolean mask or an index array."""
        return Reads(*(getattr(self, c)[index] for c in _READ_FIELDS))

    @staticmethod
    def concat(parts: Sequence[Reads]) -> Reads:
        """Rows of several tables, in order."""
        parts = [p for p in parts if len(p)]
        if not parts:
            return Reads.empty()
        return Reads(*(np.concatenate([getattr(p, c) for p in parts]) for c in _READ_FIELDS))


_READ_FIELDS = ("t", "epc", "rssi_dbm", "phase_rad", "frequency_hz", "antenna")


@dataclass(frozen=True)
class Feedback:
    """Position reports of the track (thesis eq. 3.2): time [s], x [m], y [m]."""

    t: np.ndarray
    x: np.ndarray
    y: np.ndarray

    def __len__(self) -> int:
        return int(self.t.shape[0])

    @classmethod
    def empty(cls) -> Feedback:
        """A table with no rows."""
        return cls(np.zeros(0), np.zeros(0), np.zeros(0))

    @classmethod
    def from_columns(cls, t: Any, x: Any, y: Any) -> Feedback:
        """Build from array-likes as float64."""
        return cls(*(np.asarray(c, dtype=np.float64) for c in (t, x, y)))

    @staticmethod
    def concat(parts: Sequence[Feedback]) -> Feedback:
        """Rows of several tables, in order."""
        parts = [p for p in parts if len(p)]
        if not parts:
            return Feedback.empty()
        return Feedback(*(np.concatenate([getattr(p, c) for p in parts]) for c in ("t", "x", "y")))


@dataclass(frozen=True)
class ScanLog:
    """What one scan returns, from the simulator or from hardware (:class:`~rlsar.scanner.Scanner`)."""

    feedback: Feedback
    reads: Reads

    @staticmethod
    def concat(parts: Sequence[ScanLog]) -> ScanLog:
        """Several scans as one log (feedback and reads each in order)."""
        return ScanLog(
            Feedback.concat([p.feedback for p in parts]), Reads.concat([p.reads for p in parts])
        )

    @staticmethod
    def from_parts(feedback_rows: Sequence[Sequence[float]], read_parts: Sequence[Reads]) -> ScanLog:
        """A log from (t, x, y) feedback rows and batches of reads, as a live scan collects them."""
        fb = np.array(feedback_rows, dtype=np.float64).reshape(-1, 3)
        return ScanLog(Feedback(fb[:, 0], fb[:, 1], fb[:, 2]), Reads.concat(read_parts))
