"""The CSV and Parquet files of the reads and feedback tables (docs/formats.md).

The suffix decides (``.parquet``/``.pq`` is Parquet, anything else CSV). Every
reader validates and names the file and row of the first bad value. A CSV file
is parsed straight into numbers, and its EPCs into a dictionary (checked and
trimmed once per distinct EPC); only a file that does not parse so is read
again as text, to name the row of its first value that is no number.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # pyarrow loads where files are read or written, not with the tables
    import pyarrow as pa

import numpy as np

from rlsar.errors import InputDataError
from rlsar.records.files import atomic_path
from rlsar.records.tables import (
    FEEDBACK_COLUMNS,
    MAX_EPC_CHARS,
    READ_COLUMNS,
    UHF_RFID_HZ,
    Feedback,
    Reads,
)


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
        cols["t"], cols["epc"], cols["rssi_dbm"], phase, freq,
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
    text_columns = text_columns or {}
    wanted = [*required, *optional]
    try:
        table = _load(path, wanted, tuple(text_columns), text)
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
        column = table.column(name)
        if name in text_columns:
            out[name] = _text_column(path, name, column, text_columns[name])
        else:
            out[name] = _number_column(path, name, column)
    return out


def _load(path: Path, wanted: Sequence[str], text_names: Sequence[str], text: bytes | None) -> pa.Table:
    """The file's table: Parquet as stored; CSV typed (numbers, dictionary text), else all text."""
    import pyarrow as pa
    import pyarrow.csv as pacsv
    if is_parquet(path):
        import pyarrow.parquet as pq
        names = pq.read_schema(path).names
        return pq.read_table(path, columns=[c for c in wanted if c in names])
    typed = {c: pa.dictionary(pa.int32(), pa.string()) if c in text_names else pa.float64()
             for c in wanted}
    try:  # no null values: an empty cell is a conversion error, named by the text read below
        return pacsv.read_csv(path if text is None else pa.BufferReader(text),
                              convert_options=pacsv.ConvertOptions(column_types=typed, null_values=[]))
    except pa.ArrowInvalid:
        as_text = pacsv.ConvertOptions(column_types={c: pa.string() for c in wanted})
        return pacsv.read_csv(path if text is None else pa.BufferReader(text), convert_options=as_text)


def _text_column(path: Path, name: str, column: pa.ChunkedArray, max_chars: int) -> np.ndarray:
    """A text column as a numpy array of trimmed values; an empty one or one over ``max_chars`` refused.

    Each distinct value is checked before the fixed-width numpy copy, so memory
    stays proportional to the data and not to one hostile row.
    """
    import pyarrow as pa
    if not pa.types.is_dictionary(column.type):
        import pyarrow.compute as pc
        if not (pa.types.is_string(column.type) or pa.types.is_large_string(column.type)):
            column = pc.cast(column, pa.string())
        column = pc.dictionary_encode(column)
    parts, start = [], 0
    for chunk in column.chunks:
        if chunk.null_count:
            i = int(np.flatnonzero(np.asarray(chunk.is_null()))[0])
            raise InputDataError(f"{_where(path, start + i)}: {name} is empty")
        codes = chunk.indices.to_numpy(zero_copy_only=False)
        words = [str(w).strip() for w in chunk.dictionary.to_pylist()]
        bad = np.array([not w or len(w) > max_chars for w in words], dtype=bool)
        if bad.any():
            rows = np.flatnonzero(bad[codes])
            if len(rows):
                i = int(rows[0])
                word = words[codes[i]]
                if not word:
                    raise InputDataError(f"{_where(path, start + i)}: {name} is empty")
                raise InputDataError(
                    f"{_where(path, start + i)}: {name} has {len(word)} characters, more than "
                    f"an EPC can have ({max_chars} hex characters, 496 bits)")
            words = ["" if b else w for w, b in zip(words, bad, strict=True)]  # not in this chunk
        parts.append(np.asarray(words or [""], dtype=str)[codes])
        start += len(chunk)
    return np.concatenate(parts) if parts else np.zeros(0, dtype="<U1")


def _number_column(path: Path, name: str, column: pa.ChunkedArray) -> np.ndarray:
    import pyarrow as pa
    if pa.types.is_string(column.type) or pa.types.is_large_string(column.type):
        import pyarrow.compute as pc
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
    elif pa.types.is_float64(column.type):
        numbers = column
    elif pa.types.is_integer(column.type) or pa.types.is_floating(column.type):
        import pyarrow.compute as pc
        numbers = pc.cast(column, pa.float64())
    else:
        raise InputDataError(f"{path}: column {name} is not numeric ({column.type})")
    if numbers.null_count:
        nulls = np.flatnonzero(np.asarray(numbers.is_null()))
        raise InputDataError(f"{_where(path, int(nulls[0]))}: {name} is empty")
    values = numbers.to_numpy().astype(np.float64, copy=False)
    bad = np.flatnonzero(~np.isfinite(values))
    if len(bad):
        i = int(bad[0])
        raise InputDataError(f"{_where(path, i)}: {name} is not a finite number ({float(values[i])!r})")
    return values


def _write_table(table: pa.Table, path: Path) -> None:
    import pyarrow.csv as pacsv
    with atomic_path(path) as tmp:
        if is_parquet(path):
            import pyarrow.parquet as pq
            pq.write_table(table, tmp)
        else:
            pacsv.write_csv(table, tmp)
