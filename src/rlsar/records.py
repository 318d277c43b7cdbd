"""Measurement, feedback, trajectory and scene records and their files (SPEC.md).

Tables are numpy columns, one array per column: :class:`Reads` is the
measurement list Λ of thesis eq. 3.3, :class:`Feedback` the position list Ω of
eq. 3.2, and a :class:`ScanLog` holds both for one scan. Files are CSV with a
header row or Parquet with the same columns; the suffix decides
(``.parquet``/``.pq`` is Parquet, anything else CSV). Every reader validates
and names the file and row of the first bad value.
"""

from __future__ import annotations

import json
import math
import os
import tempfile
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.csv as pacsv
import pyarrow.parquet as pq

from rlsar.errors import InputDataError

READ_COLUMNS = ("t", "epc", "rssi_dbm", "phase_rad", "frequency_hz")
FEEDBACK_COLUMNS = ("t", "x", "y")


@dataclass(frozen=True)
class Reads:
    """Tag reads, one row each (thesis eq. 3.3); all arrays have one length.

    Attributes:
        t: read time [s, Unix], float64.
        epc: tag EPC, hex text, numpy unicode array.
        rssi_dbm: received signal strength [dBm], float64.
        phase_rad: reported phase [rad] in [0, P) (SPEC.md phase convention), float64.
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
    """What one scan returns, from the simulator or from hardware (DESIGN.md)."""

    feedback: Feedback
    reads: Reads

    @staticmethod
    def concat(parts: Sequence[ScanLog]) -> ScanLog:
        """Several scans as one log (feedback and reads each in order)."""
        return ScanLog(
            Feedback.concat([p.feedback for p in parts]), Reads.concat([p.reads for p in parts])
        )


@dataclass(frozen=True)
class Move:
    """One basic movement of thesis eq. 3.1: go to (x, y) [m] at speed, reading or not."""

    x: float
    y: float
    speed_mm_min: float = 1000.0
    read: bool = True


Trajectory = list[Move]


@dataclass(frozen=True)
class SceneTag:
    """A tag in a scene: EPC, true position [m], and whether the antenna sees it."""

    epc: str
    x: float
    y: float
    z: float
    los: bool = True


@dataclass(frozen=True)
class Scene:
    """A simulated or surveyed environment (SPEC.md ``scene.json``).

    ``track`` and ``region`` are the bounds given in the file, or ``None``
    where the file leaves them to the configuration; ``extra`` keeps any other
    keys (furniture, reflectors) so that a scene survives a round trip.
    """

    tags: tuple[SceneTag, ...]
    track: dict[str, Any] | None = None
    region: dict[str, Any] | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def epcs(self) -> list[str]:
        """EPCs of the tags, in file order."""
        return [t.epc for t in self.tags]

    def positions(self) -> np.ndarray:
        """True tag positions, shape (n_tags, 3) [m]."""
        return np.array([[t.x, t.y, t.z] for t in self.tags], dtype=np.float64).reshape(-1, 3)


# --------------------------------------------------------------------------- tables


def read_reads(path: str | Path) -> Reads:
    """Read a ``measurements`` table (CSV or Parquet), validated row by row."""
    path = Path(path)
    cols = _read_table(path, READ_COLUMNS, text_columns=("epc",), optional=("antenna",))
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


def read_feedback(path: str | Path) -> Feedback:
    """Read a ``feedback`` table; at least two rows, time never going backwards."""
    path = Path(path)
    cols = _read_table(path, FEEDBACK_COLUMNS)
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
    table = pa.table({
        "t": reads.t, "epc": pa.array(reads.epc.tolist(), type=pa.string()),
        "rssi_dbm": reads.rssi_dbm, "phase_rad": reads.phase_rad,
        "frequency_hz": reads.frequency_hz, "antenna": reads.antenna,
    })
    _write_table(table, Path(path))


def write_feedback(feedback: Feedback, path: str | Path) -> None:
    """Write a ``feedback`` table (CSV or Parquet by suffix), atomically."""
    _write_table(pa.table({"t": feedback.t, "x": feedback.x, "y": feedback.y}), Path(path))


def _is_parquet(path: Path) -> bool:
    return path.suffix.lower() in (".parquet", ".pq")


def _where(path: Path, index: int) -> str:
    """Name a data row: 1-based, and for CSV also its line in the file."""
    if _is_parquet(path):
        return f"{path}: row {index + 1}"
    return f"{path}: row {index + 1} (line {index + 2})"


def _read_table(
    path: Path,
    required: Sequence[str],
    text_columns: Sequence[str] = (),
    optional: Sequence[str] = (),
) -> dict[str, np.ndarray]:
    wanted = [*required, *optional]
    try:
        if _is_parquet(path):
            names = pq.read_schema(path).names
            table = pq.read_table(path, columns=[c for c in wanted if c in names])
        else:
            convert = pacsv.ConvertOptions(
                column_types={c: pa.string() for c in wanted},
                include_columns=None,
            )
            table = pacsv.read_csv(path, convert_options=convert)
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
        if name in text_columns:
            out[name] = _text_column(path, name, column)
        else:
            out[name] = _number_column(path, name, column)
    return out


def _text_column(path: Path, name: str, column: pa.Array) -> np.ndarray:
    if pa.types.is_binary(column.type) or pa.types.is_large_binary(column.type):
        column = pc.cast(column, pa.string())
    elif not (pa.types.is_string(column.type) or pa.types.is_large_string(column.type)):
        column = pc.cast(column, pa.string())
    nulls = np.flatnonzero(np.asarray(column.is_null()))
    if len(nulls):
        raise InputDataError(f"{_where(path, int(nulls[0]))}: {name} is empty")
    values = column.to_numpy(zero_copy_only=False)
    return np.asarray(values, dtype=str) if len(values) else np.zeros(0, dtype="<U1")


def _number_column(path: Path, name: str, column: pa.Array) -> np.ndarray:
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
    with atomic_path(path) as tmp:
        if _is_parquet(path):
            pq.write_table(table, tmp)
        else:
            pacsv.write_csv(table, tmp)


def _current_umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


_UMASK = _current_umask()


@contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """Yield a temporary path beside ``path`` and move it into place on success.

    Nothing is half-written: on an error the temporary file is removed and
    ``path`` is left as it was.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp_name = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    os.close(fd)
    tmp = Path(tmp_name)
    try:
        yield tmp
        os.chmod(tmp, 0o666 & ~_UMASK)
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def write_json(data: Any, path: str | Path) -> None:
    """Write JSON atomically; ``-`` writes to standard output."""
    text = json.dumps(data, indent=2, allow_nan=False) + "\n"
    if str(path) == "-":
        import sys

        sys.stdout.write(text)
        sys.stdout.flush()
        return
    with atomic_path(path) as tmp:
        tmp.write_text(text)


def _load_json(path: Path, what: str) -> Any:
    try:
        return json.loads(path.read_text())
    except FileNotFoundError:
        raise InputDataError(f"{path}: {what} file not found") from None
    except OSError as exc:
        raise InputDataError(f"{path}: cannot read {what} ({exc.strerror})") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise InputDataError(f"{path}: not valid JSON ({exc})") from None


def _finite(path: Path, where: str, key: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise InputDataError(f"{path}: {where}: {key} must be a finite number, got {value!r}")
    return float(value)


# ----------------------------------------------------------------------- trajectory


def read_trajectory(path: str | Path) -> Trajectory:
    """Read a ``trajectory.json`` list of basic movements (thesis eq. 3.1)."""
    path = Path(path)
    data = _load_json(path, "trajectory")
    if not isinstance(data, list):
        raise InputDataError(f"{path}: a trajectory is a JSON list of moves")
    moves: Trajectory = []
    for i, item in enumerate(data):
        where = f"move {i + 1}"
        if not isinstance(item, dict):
            raise InputDataError(f"{path}: {where}: expected an object with x and y")
        for key in ("x", "y"):
            if key not in item:
                raise InputDataError(f"{path}: {where}: missing key {key}")
        speed = _finite(path, where, "speed_mm_min", item.get("speed_mm_min", 1000.0))
        if speed <= 0:
            raise InputDataError(f"{path}: {where}: speed_mm_min must be positive, got {speed}")
        read = item.get("read", True)
        if not isinstance(read, bool):
            raise InputDataError(f"{path}: {where}: read must be true or false, got {read!r}")
        moves.append(Move(_finite(path, where, "x", item["x"]),
                          _finite(path, where, "y", item["y"]), speed, read))
    return moves


def trajectory_to_list(moves: Sequence[Move]) -> list[dict[str, Any]]:
    """Moves as the JSON objects of ``trajectory.json``."""
    return [{"x": m.x, "y": m.y, "speed_mm_min": m.speed_mm_min, "read": m.read} for m in moves]


def write_trajectory(moves: Sequence[Move], path: str | Path) -> None:
    """Write ``trajectory.json``, atomically."""
    write_json(trajectory_to_list(moves), path)


# ---------------------------------------------------------------------------- scene


def read_scene(path: str | Path) -> Scene:
    """Read a ``scene.json``: tags with true positions, optional bounds and extras."""
    path = Path(path)
    data = _load_json(path, "scene")
    return scene_from_dict(data, path)


def scene_from_dict(data: Any, path: Path | str = "scene") -> Scene:
    """Validate a parsed scene object (``path`` names it in error messages)."""
    path = Path(path)
    if not isinstance(data, dict) or not isinstance(data.get("tags"), list):
        raise InputDataError(f"{path}: a scene is an object with a list of tags")
    tags: list[SceneTag] = []
    seen: set[str] = set()
    for i, item in enumerate(data["tags"]):
        where = f"tag {i + 1}"
        if not isinstance(item, dict):
            raise InputDataError(f"{path}: {where}: expected an object")
        epc = item.get("epc")
        if not isinstance(epc, str) or not epc.strip():
            raise InputDataError(f"{path}: {where}: epc is missing or empty")
        if epc in seen:
            raise InputDataError(f"{path}: {where}: epc {epc} appears twice")
        seen.add(epc)
        for key in ("x", "y", "z"):
            if key not in item:
                raise InputDataError(f"{path}: {where}: missing key {key}")
        los = item.get("los", True)
        if not isinstance(los, bool):
            raise InputDataError(f"{path}: {where}: los must be true or false, got {los!r}")
        tags.append(SceneTag(epc.strip(), *(_finite(path, where, k, item[k]) for k in "xyz"), los))
    bounds: dict[str, dict[str, Any] | None] = {}
    for section, keys in (("track", ("x", "y")), ("region", ("x", "y", "z"))):
        value = data.get(section)
        if value is None:
            bounds[section] = None
            continue
        if not isinstance(value, dict):
            raise InputDataError(f"{path}: {section} must be an object")
        for key in keys:
            if key in value:
                span = value[key]
                if not (isinstance(span, list) and len(span) == 2):
                    raise InputDataError(f"{path}: {section}.{key} must be [low, high]")
                lo, hi = (_finite(path, section, key, v) for v in span)
                if hi < lo:
                    raise InputDataError(f"{path}: {section}.{key}: {hi} is below {lo}")
        if "antenna_z" in value:
            _finite(path, section, "antenna_z", value["antenna_z"])
        bounds[section] = dict(value)
    extra = {k: v for k, v in data.items() if k not in ("tags", "track", "region")}
    return Scene(tuple(tags), bounds["track"], bounds["region"], extra)


def scene_to_dict(scene: Scene) -> dict[str, Any]:
    """A scene as the JSON object of ``scene.json``."""
    out: dict[str, Any] = {}
    if scene.track is not None:
        out["track"] = scene.track
    if scene.region is not None:
        out["region"] = scene.region
    out["tags"] = [
        {"epc": t.epc, "x": t.x, "y": t.y, "z": t.z, "los": t.los} for t in scene.tags
    ]
    out.update(scene.extra)
    return out


def write_scene(scene: Scene, path: str | Path) -> None:
    """Write ``scene.json``, atomically."""
    write_json(scene_to_dict(scene), path)


# ------------------------------------------------------------------------ directory


class LogAppender:
    """Appends feedback rows and reads to ``feedback.csv`` and ``measurements.csv`` as they come.

    Each call writes and flushes at once, so a crash loses nothing already
    received; the files are the SPEC.md formats and read back with
    :func:`read_scan_dir`.
    """

    def __init__(self, directory: str | Path) -> None:
        import csv

        directory = Path(directory)
        directory.mkdir(parents=True, exist_ok=True)
        self._files = []
        self._writers = []
        for name, header in (("feedback.csv", FEEDBACK_COLUMNS),
                             ("measurements.csv", (*READ_COLUMNS, "antenna"))):
            path = directory / name
            new = not path.exists() or path.stat().st_size == 0
            fh = path.open("a", newline="")
            writer = csv.writer(fh)
            if new:
                writer.writerow(header)
                fh.flush()
            self._files.append(fh)
            self._writers.append(writer)

    def feedback(self, rows: Sequence[Sequence[float]]) -> None:
        """Append (t, x, y) rows."""
        self._writers[0].writerows([[repr(float(v)) for v in r] for r in rows])
        self._files[0].flush()

    def reads(self, reads: Reads) -> None:
        """Append a batch of reads."""
        self._writers[1].writerows(
            [repr(float(t)), str(e), repr(float(s)), repr(float(p)), repr(float(f)), int(a)]
            for t, e, s, p, f, a in zip(reads.t, reads.epc, reads.rssi_dbm, reads.phase_rad,
                                        reads.frequency_hz, reads.antenna, strict=True))
        self._files[1].flush()

    def close(self) -> None:
        """Close both files."""
        for fh in self._files:
            fh.close()



def write_scan_dir(
    directory: str | Path,
    log: ScanLog,
    trajectory: Sequence[Move] | None = None,
    scene: Scene | None = None,
) -> None:
    """Write a recorded session as SPEC.md files in one folder."""
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    write_reads(log.reads, directory / "measurements.csv")
    write_feedback(log.feedback, directory / "feedback.csv")
    if trajectory is not None:
        write_trajectory(trajectory, directory / "trajectory.json")
    if scene is not None:
        write_scene(scene, directory / "scene.json")


def read_scan_dir(directory: str | Path) -> ScanLog:
    """Read ``measurements`` and ``feedback`` (CSV or Parquet) from a recorded folder."""
    directory = Path(directory)
    if not directory.is_dir():
        raise InputDataError(f"{directory}: not a folder")

    def find(stem: str) -> Path:
        for suffix in (".csv", ".parquet", ".pq"):
            candidate = directory / f"{stem}{suffix}"
            if candidate.exists():
                return candidate
        raise InputDataError(f"{directory}: no {stem}.csv or {stem}.parquet in it")

    return ScanLog(read_feedback(find("feedback")), read_reads(find("measurements")))
