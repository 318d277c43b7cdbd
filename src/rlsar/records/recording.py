"""A recorded session folder: the two tables (plus trajectory and scene), written live or at once."""

from __future__ import annotations

import csv
from collections.abc import Sequence
from pathlib import Path

from rlsar.config import Settings
from rlsar.config.loading import settings_to_toml
from rlsar.errors import InputDataError
from rlsar.records.files import atomic_path
from rlsar.records.scene import Scene, write_scene
from rlsar.records.table_files import read_feedback, read_reads, write_feedback, write_reads
from rlsar.records.tables import FEEDBACK_COLUMNS, READ_COLUMNS, Reads, ScanLog
from rlsar.records.trajectory import Move, write_trajectory


class LogAppender:
    """Appends feedback rows and reads to ``feedback.csv`` and ``measurements.csv`` as they come.

    Each call writes and flushes at once, so a crash loses nothing already
    received; the files are the formats of docs/formats.md and read back with
    :func:`read_scan_dir`.
    """

    def __init__(self, directory: str | Path) -> None:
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


SETTINGS_FILE = "settings.toml"  # in a recording folder: the settings it was made with


def write_settings(directory: str | Path, settings: Settings, made_by: str) -> Path:
    """Keep the session's settings with its recording, so a replay localizes as the session did."""
    path = Path(directory) / SETTINGS_FILE
    text = settings_to_toml(settings, (
        f"The settings this recording was made with ({made_by}): every key, so the file",
        "reproduces them whatever it is laid over. `rlsar replay DIR` uses it unless given",
        "--config; `rlsar localize` takes it as --config DIR/settings.toml."))
    with atomic_path(path) as tmp:
        tmp.write_text(text)
    return path


class LiveRecording:
    """A session listener that writes its recording folder scan by scan (``simulate --record``).

    After each scan the folder holds every read and position report so far and
    the moves flown (``trajectory.json``), so a killed run leaves its folder
    readable up to its last scan. A folder that held an older recording is
    started afresh.
    """

    def __init__(self, directory: str | Path, scene: Scene | None = None,
                 settings: Settings | None = None, made_by: str = "rlsar simulate") -> None:
        self.directory = Path(directory)
        self.directory.mkdir(parents=True, exist_ok=True)
        for name in ("measurements.csv", "feedback.csv", "trajectory.json", "scene.json",
                     SETTINGS_FILE):
            (self.directory / name).unlink(missing_ok=True)
        if scene is not None:
            write_scene(scene, self.directory / "scene.json")
        if settings is not None:
            write_settings(self.directory, settings, made_by)
        self._log = LogAppender(self.directory)
        self._moves: list[Move] = []

    def __call__(self, event) -> None:
        """Append one scan (a :class:`rlsar.session.StepEvent`)."""
        fb = event.log.feedback
        self._log.feedback(list(zip(fb.t.tolist(), fb.x.tolist(), fb.y.tolist(), strict=True)))
        self._log.reads(event.log.reads)
        self._moves.extend(event.trajectory)
        write_trajectory(self._moves, self.directory / "trajectory.json")

    def close(self) -> None:
        """Close the tables."""
        self._log.close()


def write_scan_dir(
    directory: str | Path,
    log: ScanLog,
    trajectory: Sequence[Move] | None = None,
    scene: Scene | None = None,
) -> None:
    """Write a recorded session in the formats of docs/formats.md in one folder."""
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
    return read_recording(directory)[0]


def complete_lines(path: Path) -> tuple[bytes, bool]:
    """A CSV file's content up to its last newline, and whether a cut-off line was left out.

    :class:`LogAppender` writes whole lines; a file that does not end in a
    newline was cut mid-write (a crash, a full disk), and its last line is not a row.
    """
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise InputDataError(f"{path}: cannot read ({exc.strerror})") from None
    if not data or data.endswith(b"\n"):
        return data, False
    end = data.rfind(b"\n")
    return (data[:end + 1] if end >= 0 else b""), True


def read_recording(directory: str | Path) -> tuple[ScanLog, list[str]]:
    """Read a recorded folder, keeping every complete row of a file cut off mid-write.

    Returns the log and the names of the CSV files whose cut-off last line was left out.
    """
    directory = Path(directory)
    if not directory.is_dir():
        raise InputDataError(f"{directory}: not a folder")

    def find(stem: str) -> Path:
        for suffix in (".csv", ".parquet", ".pq"):
            candidate = directory / f"{stem}{suffix}"
            if candidate.exists():
                return candidate
        raise InputDataError(f"{directory}: no {stem}.csv or {stem}.parquet in it")

    cut: list[str] = []

    def text_of(path: Path) -> bytes | None:
        if path.suffix != ".csv":
            return None
        text, was_cut = complete_lines(path)
        if was_cut:
            cut.append(path.name)
        return text

    feedback_path, reads_path = find("feedback"), find("measurements")
    feedback = read_feedback(feedback_path, text=text_of(feedback_path))
    reads = read_reads(reads_path, text=text_of(reads_path))
    return ScanLog(feedback, reads), cut
