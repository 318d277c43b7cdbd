"""The inventory map: every run, tag and estimate in SQLite, so a store knows its items over time.

The database is in WAL mode and every scan is committed as it arrives, so a
crash loses no finished scan. A tag whose new converged estimate lies outside
its previous converged region (the box that holds the tag,
:mod:`rlsar.sar.confidence`) by more than ``MOVED_MARGIN_M`` is flagged as
moved; ``cx``, ``cy``, ``cz`` keep the thesis' interval beside it. The schema
carries a version; older databases are migrated on open, newer ones are refused.
"""

from __future__ import annotations

import csv
import json
import os
import sqlite3
import sys
import time
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any
from urllib.parse import quote

from rlsar.errors import InputDataError
from rlsar.records.files import finite_or_none
from rlsar.sar.localizer import TagEstimate
from rlsar.session import StepEvent

SCHEMA_VERSION = 2
LOCK_WAIT_S = 30.0  # [s] a write waits this long for another writer's lock before it gives up
MOVED_MARGIN_M = 0.2  # [m] beyond the previous box, in any axis, a tag counts as moved

_SCHEMA_V1 = """
CREATE TABLE meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE runs (
    id INTEGER PRIMARY KEY, started_at REAL NOT NULL, finished_at REAL,
    command TEXT NOT NULL, planner TEXT, source TEXT, settings TEXT,
    total_distance_m REAL, all_converged INTEGER);
CREATE TABLE tags (
    epc TEXT PRIMARY KEY, first_seen REAL NOT NULL, last_seen REAL NOT NULL,
    x REAL, y REAL, z REAL, cx REAL, cy REAL, cz REAL, converged_at REAL,
    moved INTEGER NOT NULL DEFAULT 0, moved_at REAL);
CREATE TABLE estimates (
    id INTEGER PRIMARY KEY, run_id INTEGER NOT NULL REFERENCES runs(id), epc TEXT NOT NULL,
    t REAL NOT NULL, step INTEGER NOT NULL, x REAL, y REAL, z REAL,
    cx REAL, cy REAL, cz REAL, dop REAL, converged INTEGER NOT NULL, reads INTEGER NOT NULL);
CREATE INDEX estimates_by_tag ON estimates (epc, t);
"""

_MIGRATIONS: dict[int, str] = {  # version → SQL that brings a database from version - 1
    2: """
ALTER TABLE estimates ADD COLUMN region_cx REAL;
ALTER TABLE estimates ADD COLUMN region_cy REAL;
ALTER TABLE estimates ADD COLUMN region_cz REAL;
ALTER TABLE tags ADD COLUMN region_cx REAL;
ALTER TABLE tags ADD COLUMN region_cy REAL;
ALTER TABLE tags ADD COLUMN region_cz REAL;
""",
}


def _run_script(db: sqlite3.Connection, script: str) -> None:
    """Run ``;``-separated statements inside the caller's transaction."""
    for statement in script.split(";"):
        if statement.strip():
            db.execute(statement)


def _locked(path: Path, exc: Exception) -> str:
    return f"{path}: the inventory stayed busy for {LOCK_WAIT_S:.0f} s ({exc})"


def default_path() -> Path:
    """``$RLSAR_DB``, else ``$XDG_DATA_HOME/rlsar/inventory.sqlite`` (``~/.local/share``)."""
    env = os.environ.get("RLSAR_DB")
    if env:
        return Path(env)
    base = os.environ.get("XDG_DATA_HOME") or str(Path.home() / ".local" / "share")
    return Path(base) / "rlsar" / "inventory.sqlite"


@dataclass(frozen=True)
class TagRecord:
    """A tag's latest converged position and whether it has moved."""

    epc: str
    x: float | None
    y: float | None
    z: float | None
    cx: float | None
    cy: float | None
    cz: float | None
    converged_at: float | None
    moved: bool
    last_seen: float


class Inventory:
    """An open inventory database."""

    def __init__(self, path: str | Path | None = None, *, readonly: bool = False) -> None:
        self.path = Path(path) if path is not None else default_path()
        self.readonly = readonly
        if readonly:
            self.db = self._open_readonly()
            return
        self.path.parent.mkdir(parents=True, exist_ok=True)
        try:
            self.db = sqlite3.connect(self.path, timeout=LOCK_WAIT_S)
            self.db.execute("PRAGMA journal_mode=WAL")
            self._migrate()
        except sqlite3.OperationalError as exc:
            raise InputDataError(_locked(self.path, exc)) from None
        except sqlite3.DatabaseError as exc:
            raise InputDataError(f"{self.path}: not an rlsar inventory ({exc})") from None

    def _open_readonly(self) -> sqlite3.Connection:
        """Open for reading only (``list``, ``show``, ``export``): nothing is created or migrated.

        A WAL database opened read-only needs its ``-shm`` file; where the
        folder is read-only too (a read-only mount, an archive) and that file
        cannot be made, the database is opened as immutable: no process can
        be writing a WAL beside it then.
        """
        if not self.path.is_file():
            raise InputDataError(f"{self.path}: no inventory here")
        uri = f"file:{quote(str(self.path.resolve()))}?mode=ro"
        db = None
        try:
            for suffix in ("", "&immutable=1"):
                db = sqlite3.connect(uri + suffix, uri=True, timeout=LOCK_WAIT_S)
                try:
                    version = self._stored_version(db)
                    break
                except sqlite3.OperationalError:
                    db.close()
                    if suffix:
                        raise
        except sqlite3.DatabaseError as exc:
            raise InputDataError(f"{self.path}: cannot read the inventory ({exc})") from None
        if version != SCHEMA_VERSION:
            db.close()
            raise InputDataError(f"{self.path}: inventory schema {version}, this rlsar reads "
                                 f"{SCHEMA_VERSION}; open it once with a writing command to migrate")
        return db

    def _stored_version(self, db: sqlite3.Connection) -> int:
        """The schema version in ``meta``; a missing or damaged one is one InputDataError."""
        tables = {r[0] for r in db.execute("SELECT name FROM sqlite_master WHERE type='table'")}
        if "meta" not in tables:
            raise InputDataError(f"{self.path}: not an rlsar inventory (no meta table)")
        row = db.execute("SELECT value FROM meta WHERE key='schema_version'").fetchone()
        try:
            return int(row[0])
        except (TypeError, ValueError):
            raise InputDataError(f"{self.path}: the inventory's meta table is damaged "
                                 f"(schema_version {None if row is None else row[0]!r})") from None

    def _migrate(self) -> None:
        """Create or migrate the schema inside one write lock (``BEGIN IMMEDIATE``).

        Several processes may open a new database at once: the first creates
        it, the others wait for its lock and then find it made.
        """
        self.db.isolation_level = None  # explicit transactions: executescript would commit early
        try:
            self.db.execute("BEGIN IMMEDIATE")
            try:
                self._migrate_locked()
                self.db.execute("COMMIT")
            except BaseException:
                self.db.execute("ROLLBACK")
                raise
        finally:
            self.db.isolation_level = ""

    def _migrate_locked(self) -> None:
        tables = {r[0] for r in self.db.execute("SELECT name FROM sqlite_master WHERE type='table'")}
        if not tables:  # a new database: version 1, then every migration
            _run_script(self.db, _SCHEMA_V1)
            self.db.execute("INSERT INTO meta VALUES ('schema_version', '1')")
        version = self._stored_version(self.db)
        if version > SCHEMA_VERSION:
            raise InputDataError(
                f"{self.path}: inventory schema {version} is newer than this rlsar ({SCHEMA_VERSION})")
        for v in range(version + 1, SCHEMA_VERSION + 1):
            _run_script(self.db, _MIGRATIONS[v])
        self.db.execute("UPDATE meta SET value=? WHERE key='schema_version'", (str(SCHEMA_VERSION),))

    @contextmanager
    def _write(self) -> Iterator[None]:
        """One transaction; a lock held past ``LOCK_WAIT_S`` is one :class:`InputDataError`."""
        try:
            with self.db:
                yield
        except sqlite3.OperationalError as exc:
            raise InputDataError(_locked(self.path, exc)) from None

    @property
    def schema_version(self) -> int:
        """The schema version stored in the database."""
        return int(self.db.execute("SELECT value FROM meta WHERE key='schema_version'").fetchone()[0])

    def start_run(self, command: str, *, planner: str | None = None, source: str | None = None,
                  settings: dict[str, Any] | None = None) -> int:
        """Record the start of a run; returns its id."""
        with self._write():
            cur = self.db.execute(
                "INSERT INTO runs (started_at, command, planner, source, settings) VALUES (?,?,?,?,?)",
                (time.time(), command, planner, source, json.dumps(settings) if settings else None))
        return int(cur.lastrowid)

    def record(self, run_id: int, step: int, estimates: Sequence[TagEstimate],
               t: float | None = None) -> None:
        """Store one scan's estimates, committed at once."""
        now = time.time() if t is None else t
        rows = [(run_id, e.epc, now, step, *(e.position or (None, None, None)),
                 *(finite_or_none(v) for v in e.interval), finite_or_none(e.dop), int(e.converged), e.reads,
                 *(finite_or_none(v) for v in e.region))
                for e in estimates if e.reads > 0]
        with self._write():
            self.db.executemany(
                "INSERT INTO estimates (run_id, epc, t, step, x, y, z, cx, cy, cz, dop, converged, "
                "reads, region_cx, region_cy, region_cz) VALUES (?,?,?,?,?,?,?,?,?,?,?,?,?,?,?,?)",
                rows)
            for r in rows:
                self.db.execute("INSERT INTO tags (epc, first_seen, last_seen) VALUES (?,?,?) "
                                "ON CONFLICT(epc) DO UPDATE SET last_seen=excluded.last_seen",
                                (r[1], now, now))

    def finish_run(self, run_id: int, estimates: Sequence[TagEstimate], *,
                   total_distance_m: float | None = None, all_converged: bool | None = None,
                   margin_m: float = MOVED_MARGIN_M) -> list[str]:
        """Close a run: update each converged tag's position; returns the EPCs flagged as moved."""
        now = time.time()
        moved: list[str] = []
        with self._write():
            for e in estimates:
                if not e.converged or e.position is None:
                    continue
                prev = self.db.execute(
                    "SELECT x, y, z, COALESCE(region_cx, cx), COALESCE(region_cy, cy), "
                    "COALESCE(region_cz, cz) FROM tags WHERE epc=?", (e.epc,)).fetchone()
                is_moved = False
                if prev is not None and prev[0] is not None:
                    for axis in range(3):
                        half = (prev[3 + axis] or 0.0) / 2
                        if abs(e.position[axis] - prev[axis]) > half + margin_m:
                            is_moved = True
                if is_moved:
                    moved.append(e.epc)
                self.db.execute(
                    "UPDATE tags SET x=?, y=?, z=?, cx=?, cy=?, cz=?, region_cx=?, region_cy=?, "
                    "region_cz=?, converged_at=?, last_seen=?, "
                    "moved=CASE WHEN ? THEN 1 ELSE moved END, "
                    "moved_at=CASE WHEN ? THEN ? ELSE moved_at END WHERE epc=?",
                    (*e.position, *(finite_or_none(v) for v in e.interval),
                     *(finite_or_none(v) for v in e.region), now, now, is_moved, is_moved, now, e.epc))
            self.db.execute("UPDATE runs SET finished_at=?, total_distance_m=?, all_converged=? "
                            "WHERE id=?", (now, total_distance_m,
                                           None if all_converged is None else int(all_converged),
                                           run_id))
        return moved

    def tags(self) -> list[TagRecord]:
        """Every tag the inventory knows, by EPC."""
        rows = self.db.execute("SELECT epc, x, y, z, cx, cy, cz, converged_at, moved, last_seen "
                               "FROM tags ORDER BY epc").fetchall()
        return [TagRecord(r[0], *r[1:8], bool(r[8]), r[9]) for r in rows]

    def history(self, epc: str) -> list[dict[str, Any]]:
        """Every stored estimate of one tag, oldest first."""
        cur = self.db.execute("SELECT run_id, t, step, x, y, z, cx, cy, cz, dop, converged, reads, "
                              "region_cx, region_cy, region_cz "
                              "FROM estimates WHERE epc=? ORDER BY t, id", (epc,))
        names = [d[0] for d in cur.description]
        return [dict(zip(names, r, strict=True)) for r in cur.fetchall()]

    def export_csv(self, out: str | Path) -> int:
        """Write every estimate as CSV (``-`` for standard output); returns the row count."""
        cur = self.db.execute("SELECT run_id, epc, t, step, x, y, z, cx, cy, cz, dop, converged, reads, "
                              "region_cx, region_cy, region_cz FROM estimates ORDER BY t, id")
        names = [d[0] for d in cur.description]
        rows = cur.fetchall()
        fh = sys.stdout if str(out) == "-" else open(out, "w", newline="")
        try:
            writer = csv.writer(fh)
            writer.writerow(names)
            writer.writerows(rows)
        finally:
            if fh is not sys.stdout:
                fh.close()
        return len(rows)

    def close(self) -> None:
        """Close the database."""
        self.db.close()


class InventoryRecorder:
    """A session listener that writes every scan to the inventory as it arrives.

    A write that fails (another writer held the lock past ``LOCK_WAIT_S``)
    does not end the session: ``error`` keeps the one-line reason, nothing
    more is written, and the session's own result is unaffected.
    """

    def __init__(self, inventory: Inventory, run_id: int) -> None:
        self.inventory = inventory
        self.run_id = run_id
        self.error: str | None = None

    def __call__(self, event: StepEvent) -> None:
        """Store the scan's estimates."""
        if self.error is not None:
            return
        try:
            self.inventory.record(self.run_id, event.step, event.estimates)
        except InputDataError as exc:
            self.error = str(exc)
