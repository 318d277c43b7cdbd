"""The hardware scanner: a trajectory on the real track while the reader reads on its own thread.

Every feedback row and every read is appended to ``feedback.csv`` and
``measurements.csv`` in the record folder as it arrives (a crash loses
nothing). A fault (grbl alarm or error, lost serial link, reader failure)
sends a feed hold, stops the reader and raises :class:`ScanAborted`, which
carries the partial log. A reader fails in the background either by saying so
(its fault callback) or by going silent where it read tags before
(``[reader] silence_s``); both end the scan the same way.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Sequence
from pathlib import Path

from rlsar.devices.grbl import GrblTrack
from rlsar.devices.readers import PositionFedReader, Reader
from rlsar.errors import ReaderError, RlsarError, TrackError
from rlsar.records import LogAppender, Move, Reads, ScanLog

SPOT_M = 0.1  # [m] the antenna positions where reads came are remembered on a grid this fine


class ScanAborted(TrackError):
    """A scan ended on a fault; ``log`` holds everything recorded before it."""

    def __init__(self, message: str, log: ScanLog) -> None:
        super().__init__(message)
        self.log = log


class LeaseLapsed(TrackError):
    """The one who asked for the scan stopped renewing it (the edge's lease)."""


class HardwareScanner:
    """Scans on a grbl track with a reader (thesis §3.2.1); a :class:`~rlsar.scanner.Scanner`.

    Args:
        track: a connected :class:`GrblTrack`.
        reader: any :class:`~rlsar.devices.readers.Reader`.
        record: folder that receives ``feedback.csv`` and ``measurements.csv`` as they grow.
        silence_s: no read for this long, while reading where reads came before, is a
            reader fault (``[reader] silence_s``); ``None`` turns the check off.
    """

    def __init__(self, track: GrblTrack, reader: Reader, *, record: str | Path | None = None,
                 silence_s: float | None = 10.0) -> None:
        self.track = track
        self.reader = reader
        self.record = Path(record) if record is not None else None
        self.silence_s = silence_s
        self._lock = threading.Lock()
        self._fb_rows: list[tuple[float, float, float]] = []
        self._read_parts: list[Reads] = []
        self._spots: set[tuple[int, int]] = set()  # where reads came, over every scan so far

    def _spot(self, x: float, y: float) -> tuple[int, int]:
        return (round(x / SPOT_M), round(y / SPOT_M))

    def _read_here_before(self, x: float, y: float) -> bool:
        i, j = self._spot(x, y)
        return any((i + di, j + dj) in self._spots for di in (-1, 0, 1) for dj in (-1, 0, 1))

    @property
    def position(self) -> tuple[float, float]:
        """Antenna (x, y) [m] from the last status report."""
        return self.track.position_m

    def partial(self) -> ScanLog:
        """What the scan in progress (or the last one) has recorded so far."""
        with self._lock:
            return ScanLog.from_parts(self._fb_rows, list(self._read_parts))

    def scan(self, trajectory: Sequence[Move], *,
             stop_if: Callable[[], str | None] | None = None) -> ScanLog:
        """Fly the moves, reading where flagged; on a fault raise ScanAborted with what was kept.

        Args:
            trajectory: the moves.
            stop_if: asked before every move and with every feedback row; a reason it
                returns stops the scan like a fault (the edge's lease, a lapsed server).
        """
        fb_rows: list[tuple[float, float, float]] = []
        read_parts: list[Reads] = []
        with self._lock:  # a refused scan reports nothing, not the last scan's rows
            self._fb_rows, self._read_parts = fb_rows, read_parts
        for i, m in enumerate(trajectory):  # refuse the whole trajectory before moving at all
            self.track.track.require(m.x, m.y, f"move {i + 1}")
            self.track.require_speed(m.speed_mm_min, f"move {i + 1}")
        reading = threading.Event()
        out = LogAppender(self.record) if self.record is not None else None
        observe = self.reader.observe if isinstance(self.reader, PositionFedReader) else None
        faults: list[str] = []
        quiet_since = [self.track.clock()]  # the last read, or the start of reading

        def on_reads(reads: Reads) -> None:
            if not reading.is_set() or not len(reads):
                return
            with self._lock:
                read_parts.append(reads)
                if out is not None:
                    out.reads(reads)
                quiet_since[0] = self.track.clock()
                self._spots.add(self._spot(*self.track.position_m))

        def on_fault(message: str) -> None:
            with self._lock:
                faults.append(message)

        def check_reader(t: float, x: float, y: float) -> None:
            if faults:
                raise ReaderError(faults[0])
            if (reading.is_set() and self.silence_s is not None
                    and t - quiet_since[0] > self.silence_s and self._read_here_before(x, y)):
                raise ReaderError(
                    f"the reader went silent: no read for {t - quiet_since[0]:.1f} s while the "
                    f"antenna passed ({x:.2f}, {y:.2f}) m, where it read tags before "
                    f"([reader] silence_s = {self.silence_s:g}); check the reader and its antenna")

        def check_lease() -> None:
            reason = stop_if() if stop_if is not None else None
            if reason:
                raise LeaseLapsed(reason)

        def on_feedback(t: float, x: float, y: float) -> None:
            with self._lock:
                fb_rows.append((t, x, y))
                if out is not None:
                    out.feedback([(t, x, y)])
            if observe is not None:  # asked once per scan, not per feedback row
                observe(t, x, y)
            check_reader(t, x, y)
            check_lease()

        def log() -> ScanLog:
            with self._lock:
                return ScanLog.from_parts(fb_rows, read_parts)

        try:
            self.reader.start(on_reads, on_fault)
            on_feedback(self.track.clock(), *self.track.poll())
            for m in trajectory:
                check_lease()
                if m.read and not reading.is_set():
                    quiet_since[0] = self.track.clock()
                    reading.set()
                elif not m.read:
                    reading.clear()
                self.track.move_to(m.x, m.y, m.speed_mm_min, on_feedback)
            reading.clear()
            check_reader(self.track.clock(), *self.track.position_m)
        except RlsarError as exc:
            done = self.track.halt()
            raise ScanAborted(f"scan stopped: {exc} ({done})", log()) from None
        except Exception as exc:  # any other fault stops the motion just the same
            done = self.track.halt()
            raise ScanAborted(f"scan stopped: {type(exc).__name__}: {exc} ({done})", log()) from exc
        except BaseException:  # Ctrl-C or a signal turned into an exit: the track must not fly on
            self.track.halt()
            raise
        finally:
            self.reader.stop()
            if out is not None:
                out.close()
        return log()
