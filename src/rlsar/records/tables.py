"""The reads and feedback tables (thesis eq. 3.2–3.3) and their CSV or Parquet files.

Files are CSV with a header row or Parquet with the same columns; the suffix
decides (``.parquet``/``.pq`` is Parquet, anything else CSV). Every reader
validates and names the file and row of the first bad value.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:  # pyarrow loads where files are read or written, not with the tables
    import pyarrow as pa

import numpy as np

from rlsar.errors import InputDataError
from rlsar.records.files import atomic_path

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


def is_parquet(path: Path) -> bool:
    """Whether the suffix makes ``path`` a Parquet file (``.parquet``, ``.pq``)."""
    return path.suffix.lower() in (".parquet", ".pq")


def read_reads(path: str | Path, *, text: bytes | None = None) -> Reads:
    """Read a ``measurements`` table (CSV or Parquet), validated row by row.

    ``text``: the CSV file's content, already read (messages still name ``path``).
    """
    path = Path(path)
    cols = _read_table(path, READ_COLUMNS, text_columns={"epc": MAX_EPC_CHARS},
                       optional=("antenna",), text=text)
    n = cols["t"].shape[0]
    epc = cols["epc"]
    empty = np.flatnonzero(np.char.str_len(np.char.strip(epc)) == 0) if n else []
    if len(empty):
        raise InputDataError(f"{_where(path, int(empty[0]))}: epc is empty")
    phase = cols["phase_rad"]
    bad = np.flatnonzero((phase < 0) | (phase > 2 * math.pi))
    if len(bad):
        i = int(bad[0])
        raise InputDataError(f"{_where(path, i)}: phase_rad {float(phase[i])!r} is outside [0, 2π]")
    freq = cols["frequency_hz"]
    bad = np.flatnonzero(freq <= 0)
    if len(bad):
        i = int(bad[0])
        raise InputDataError(f"{_where(path, i)}: frequency_hz {float(freq[i])!r} is not positive")
    bad = np.flatnonzero((freq < UHF_RFID_HZ[0]) | (freq > UHF_RFID_HZ[1]))
    if len(bad):
        i, value = int(bad[0]), float(freq[bad[0]])
        unit = " (in MHz? write Hz, 915e6)" if 840 <= value <= 960 else \
            " (in kHz? write Hz, 915e6)" if 840e3 <= value <= 960e3 else ""
        raise InputDataError(f"{_where(path, i)}: frequency_hz {value!r} is outside UHF RFID's "
                             f"840–960 MHz{unit}")
    antenna = cols.get("antenna")
    if antenna is not None:
        frac = np.flatnonzero(antenna != np.round(antenna))
        if len(frac):
            i = int(frac[0])
            raise InputDataError(f"{_where(path, i)}: antenna {float(antenna[i])!r} is not an integer")
    return Reads.from_columns(
        cols["t"], np.char.strip(epc), cols["rssi_dbm"], phase, freq,
        None if antenna is None else antenna.astype(np.int64),
    )


def read_feedback(path: str | Path, *, text: bytes | None = None) -> Feedback:
    """Read a ``feedback`` table; at least two rows, time never going backwards.

    ``text``: the CSV file's content, already read (messages still name ``path``).
    """
    path = Path(path)
    cols = _read_table(path, FEEDBACK_COLUMNS, text=text)
    t = cols["t"]
    if t.shape[0] < 2:
        raise InputDataError(f"{path}: feedback needs at least 2 rows, found {t.shape[0]}")
    back = np.flatnonzero(np.diff(t) < 0)
    if len(back):
        i = int(back[0]) + 1
        raise InputDataError(
            f"{_where(path, i)}: time goes backwards ({float(t[i])!r} after {float(t[i - 1])!r})"
        )
    return Feedback(t, cols["x"], cols["y"])


def write_reads(reads: Reads, path: str | Path) -> None:
    """Write a ``measurements`` table (CSV or Parquet by suffix), atomically."""
    import pyarrow as pa
    table = pa.table({
        "t": reads.t, "epc": pa.array(reads.epc.tolist(), type=pa.string()),
        "rssi_dbm": reads.rssi_dbm, "phase_rad": reads.phase_rad,
        "frequency_hz": reads.frequency_hz, "antenna": reads.antenna,
    })
    _write_table(table, Path(path))


def write_feedback(feedback: Feedback, path: str | Path) -> None:
    """Write a ``feedback`` table (CSV or Parquet by suffix), atomically."""
    import pyarrow as pa
    _write_table(pa.table({"t": feedback.t, "x": feedback.x, "y": feedback.y}), Path(path))


def _where(path: Path, index: int) -> str:
    """Name a data row: 1-based, and for CSV also its line in the file."""
    if is_parquet(path):
        return f"{path}: row {index + 1}"
    return f"{path}: row {index + 1} (line {index + 2})"


def _read_table(
    path: Path,
    required: Sequence[str],
    text_columns: dict[str, int] | None = None,
    optional: Sequence[str] = (),
    text: bytes | None = None,
) -> dict[str, np.ndarray]:
    import pyarrow as pa
    import pyarrow.csv as pacsv
    import pyarrow.parquet as pq
    wanted = [*required, *optional]
    try:
        if is_parquet(path):
            names = pq.read_schema(path).names
            table = pq.read_table(path, columns=[c for c in wanted if c in names])
        else:
            convert = pacsv.ConvertOptions(
                column_types={c: pa.string() for c in wanted},
                include_columns=None,
            )
            source = path if text is None else pa.BufferReader(text)
            table = pacsv.read_csv(source, convert_options=convert)
    except FileNotFoundError:
        raise InputDataError(f"{path}: file not found") from None
    except (OSError, pa.ArrowException) as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise InputDataError(f"{path}: cannot read table ({first})") from None
    missing = [c for c in required if c not in table.column_names]
    if missing:
        raise InputDataError(
            f"{path}: missing column {', '.join(missing)} (has: {', '.join(table.column_names)})"
        )
    out: dict[str, np.ndarray] = {}
    for name in wanted:
        if name not in table.column_names:
            continue
        column = table.column(name).combine_chunks()
        if text_columns and name in text_columns:
            out[name] = _text_column(path, name, column, text_columns[name])
        else:
            out[name] = _number_column(path, name, column)
    return out


def _text_column(path: Path, name: str, column: pa.Array, max_chars: int) -> np.ndarray:
    """A text column as a numpy array, values longer than ``max_chars`` refused first.

    The check runs on the Arrow column, before the fixed-width numpy copy, so
    memory stays proportional to the data and not to one hostile row.
    """
    import pyarrow as pa
    import pyarrow.compute as pc
    if pa.types.is_binary(column.type) or pa.types.is_large_binary(column.type):
        column = pc.cast(column, pa.string())
    elif not (pa.types.is_string(column.type) or pa.types.is_large_string(column.type)):
        column = pc.cast(column, pa.string())
    nulls = np.flatnonzero(np.asarray(column.is_null()))
    if len(nulls):
        raise InputDataError(f"{_where(path, int(nulls[0]))}: {name} is empty")
    length = np.asarray(pc.utf8_length(pc.utf8_trim_whitespace(column)))
    long = np.flatnonzero(length > max_chars)
    if len(long):
        i = int(long[0])
        raise InputDataError(f"{_where(path, i)}: {name} has {int(length[i])} characters, more than "
                             f"an EPC can have ({max_chars} hex characters, 496 bits)")
    values = column.to_numpy(zero_copy_only=False)
    return np.asarray(values, dtype=str) if len(values) else np.zeros(0, dtype="<U1")


def _number_column(path: Path, name: str, column: pa.Array) -> np.ndarray:
    import pyarrow as pa
    import pyarrow.compute as pc
    if pa.types.is_string(column.type) or pa.types.is_large_string(column.type):
        try:
            numbers = pc.cast(column, pa.float64())
        except pa.ArrowInvalid:
            for i, text in enumerate(column.to_pylist()):
                try:
                    float(text)
                except (TypeError, ValueError):
                    raise InputDataError(
                        f"{_where(path, i)}: {name} is not a number ({text!r})"
                    ) from None
            raise InputDataError(f"{path}: {name} has a value that is not a number") from None
    elif pa.types.is_integer(column.type) or pa.types.is_floating(column.type):
        numbers = pc.cast(column, pa.float64())
    else:
        raise InputDataError(f"{path}: column {name} is not numeric ({column.type})")
    nulls = np.flatnonzero(np.asarray(numbers.is_null()))
    if len(nulls):
        raise InputDataError(f"{_where(path, int(nulls[0]))}: {name} is empty")
    values = numbers.to_numpy(zero_copy_only=False).astype(np.float64, copy=False)
    bad = np.flatnonzero(~np.isfinite(values))
    if len(bad):
        i = int(bad[0])
        raise InputDataError(f"{_where(path, i)}: {name} is not a finite number ({float(values[i])!r})")
    return values


def _write_table(table: pa.Table, path: Path) -> None:
    import pyarrow.csv as pacsv
    import pyarrow.parquet as pq
    with atomic_path(path) as tmp:
        if is_parquet(path):
            pq.write_table(table, tmp)
        else:
            pacsv.write_csv(table, tmp)

