"""The inventory map: every run, tag and estimate, so a store knows its items over time.

Every scan is committed as it arrives, one transaction each, so a crash loses
no finished scan and a killed run stays in the database unfinished
(``finished_at`` empty). Runs carry the store and track they ran on
(``[site]``); a tag is one row wherever it was seen, so a tag whose new
converged estimate lies outside its previous converged region (the box that
holds the tag, :mod:`rlsar.sar.confidence`) by more than ``MOVED_MARGIN_M`` is
flagged as moved, whichever track saw it before. ``cx``, ``cy``, ``cz`` keep
the thesis' interval beside the region. The schema carries a version; older
databases are migrated on open, newer ones are refused.
"""

from __future__ import annotations

import csv
import json
import os
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from rlsar.errors import InputDataError
from rlsar.inventory.engines import PostgresEngine, SqliteEngine, Tx, is_postgres_url
from rlsar.inventory.schema import MIGRATIONS, SCHEMA_V1, SCHEMA_VERSION, statements
from rlsar.records.files import finite_or_none
from rlsar.sar.localizer import TagEstimate
from rlsar.session import StepEvent

MOVED_MARGIN_M = 0.2  # [m] beyond the previous box, in any axis, a tag counts as moved
DEFAULT_SITE = "default"
ESTIMATE_COLUMNS = ("run_id", "epc", "t", "step", "x", "y", "z", "cx", "cy", "cz", "dop", "converged",
                    "reads", "region_cx", "region_cy", "region_cz")


LENGTH_COLUMNS = frozenset(("x", "y", "z", "cx", "cy", "cz", "region_cx", "region_cy", "region_cz"))
MM_DIGITS = 3  # [m] positions and sizes are given to the millimetre in the API and the export


def rounded_mm(value: float | None) -> float | None:
    """A length [m] to the millimetre (None stays None)."""
    return None if value is None else round(float(value), MM_DIGITS)


def iso_time(t: float | None) -> str | None:
    """Unix seconds as ISO 8601 in UTC (``2026-12-17T15:20:00Z``), None for None."""
    if t is None:
        return None
    return datetime.fromtimestamp(float(t), tz=UTC).strftime("%Y-%m-%dT%H:%M:%SZ")


def default_path() -> Path:
    """``$RLSAR_DB``, else ``$XDG_DATA_HOME/rlsar/inventory.sqlite`` (``~/.local/share``)."""
    env = os.environ.get("RLSAR_DB")
    if env:
        return Path(env)
    base = os.environ.get("XDG_DATA_HOME") or str(Path.home() / ".local" / "share")
    return Path(base) / "rlsar" / "inventory.sqlite"


@dataclass(frozen=True)
class TagRecord:
    """A tag's latest converged position, where it was last seen, and whether it has moved."""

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
    site: str | None = None
    track: str | None = None
    region: tuple[float | None, float | None, float | None] = (None, None, None)
    label: str | None = None


class Inventory:
    """An open inventory: a SQLite file (a path) or a PostgreSQL database (a ``postgresql://`` URL).

    Args:
        target: the path or URL; ``None`` is :func:`default_path` (or ``$RLSAR_DB``).
        readonly: open for reading only (``list``, ``show``, ``export``, the web map):
            nothing is created or migrated.
    """

    def __init__(self, target: str | Path | None = None, *, readonly: bool = False) -> None:
        env = os.environ.get("RLSAR_DB")
        if target is None and env and is_postgres_url(env):
            target = env
        self.readonly = readonly
        if is_postgres_url(target):
            self.engine: SqliteEngine | PostgresEngine = PostgresEngine(str(target), readonly=readonly)
        else:
            path = Path(target) if target is not None else default_path()
            self.engine = SqliteEngine(path, readonly=readonly)
        self.where = self.engine.where
        self._labels: dict[int, dict[str, str]] = {}  # run → EPC → what the item is
        try:
            if readonly:
                with self.engine.read() as tx:
                    version = self._stored_version(tx)
                if version != SCHEMA_VERSION:
                    raise InputDataError(f"{self.where}: inventory schema {version}, this rlsar reads "
                                         f"{SCHEMA_VERSION}; open it once with a writing command to "
                                         f"migrate")
            else:
                self._migrate()
        except BaseException:
            self.engine.close()
            raise

    @property
    def path(self) -> Path | None:
        """The SQLite file (``None`` on PostgreSQL)."""
        return getattr(self.engine, "path", None)

    def _migrate(self) -> None:
        """Create or migrate the schema inside one lock that every opener waits for.

        Several processes may open a new database at once: the first creates
        it, the others wait for its lock and then find it made.
        """
        with self.engine.write(schema=True) as tx:
            if not self.engine.tables(tx):  # a new database: version 1, then every migration
                for statement in statements(SCHEMA_V1.format(id=self.engine.id_column)):
                    tx.execute(statement)
                tx.execute("INSERT INTO meta VALUES ('schema_version', '1')")
            version = self._stored_version(tx)
            if version > SCHEMA_VERSION:
                raise InputDataError(f"{self.where}: inventory schema {version} is newer than this "
                                     f"rlsar ({SCHEMA_VERSION})")
            for v in range(version + 1, SCHEMA_VERSION + 1):
                for statement in statements(MIGRATIONS[v]):
                    tx.execute(statement)
            tx.execute("UPDATE meta SET value=? WHERE key='schema_version'", (str(SCHEMA_VERSION),))

    def _stored_version(self, tx: Tx) -> int:
        """The schema version in ``meta``; a missing or damaged one is one InputDataError."""
        if "meta" not in self.engine.tables(tx):
            raise InputDataError(f"{self.where}: not an rlsar inventory (no meta table)")
        rows = tx.execute("SELECT value FROM meta WHERE key='schema_version'")
        try:
            return int(rows[0][0])
        except (IndexError, TypeError, ValueError):
            raise InputDataError(f"{self.where}: the inventory's meta table is damaged "
                                 f"(schema_version {rows[0][0] if rows else None!r})") from None

    @property
    def schema_version(self) -> int:
        """The schema version stored in the database."""
        with self.engine.read() as tx:
            return self._stored_version(tx)

    def start_run(self, command: str, *, planner: str | None = None, source: str | None = None,
                  settings: dict[str, Any] | None = None, site: str = DEFAULT_SITE,
                  track: str = DEFAULT_SITE, labels: dict[str, str] | None = None) -> int:
        """Record the start of a run on one store's track; returns its id.

        ``labels`` names the items behind EPCs (a scene's ``items``); the tags keep them.
        """
        with self.engine.write() as tx:
            rows = tx.execute(
                "INSERT INTO runs (started_at, command, planner, source, settings, site, track) "
                "VALUES (?,?,?,?,?,?,?) RETURNING id",
                (time.time(), command, planner, source, json.dumps(settings) if settings else None,
                 site, track))
        run_id = int(rows[0][0])
        self._labels[run_id] = dict(labels or {})
        return run_id

    def record(self, run_id: int, step: int, estimates: Sequence[TagEstimate],
               t: float | None = None) -> None:
        """Store one scan's estimates, committed at once."""
        now = time.time() if t is None else t
        rows = [(run_id, e.epc, now, step, *(e.position or (None, None, None)),
                 *(finite_or_none(v) for v in e.interval), finite_or_none(e.dop), int(e.converged),
                 e.reads, *(finite_or_none(v) for v in e.region))
                for e in estimates if e.reads > 0]
        with self.engine.write() as tx:
            site, track = tx.execute("SELECT site, track FROM runs WHERE id=?", (run_id,))[0]
            tx.executemany(f"INSERT INTO estimates ({', '.join(ESTIMATE_COLUMNS)}) "
                           f"VALUES ({','.join('?' * len(ESTIMATE_COLUMNS))})", rows)
            labels = self._labels.get(run_id, {})
            tx.executemany(
                "INSERT INTO tags (epc, first_seen, last_seen, site, track, label) VALUES (?,?,?,?,?,?) "
                "ON CONFLICT(epc) DO UPDATE SET last_seen=excluded.last_seen, site=excluded.site, "
                "track=excluded.track, label=COALESCE(excluded.label, tags.label)",
                [(r[1], now, now, site, track, labels.get(r[1])) for r in rows])

    def finish_run(self, run_id: int, estimates: Sequence[TagEstimate], *,
                   total_distance_m: float | None = None, all_converged: bool | None = None,
                   margin_m: float = MOVED_MARGIN_M) -> list[str]:
        """Close a run: update each converged tag's position; returns the EPCs flagged as moved."""
        now = time.time()
        moved: list[str] = []
        with self.engine.write() as tx:
            site, track = tx.execute("SELECT site, track FROM runs WHERE id=?", (run_id,))[0]
            for e in estimates:
                if not e.converged or e.position is None:
                    continue
                prev = tx.execute(
                    "SELECT x, y, z, COALESCE(region_cx, cx), COALESCE(region_cy, cy), "
                    "COALESCE(region_cz, cz) FROM tags WHERE epc=?", (e.epc,))
                is_moved = False
                if prev and prev[0][0] is not None:
                    for axis in range(3):
                        half = (prev[0][3 + axis] or 0.0) / 2
                        if abs(e.position[axis] - prev[0][axis]) > half + margin_m:
                            is_moved = True
                if is_moved:
                    moved.append(e.epc)
                tx.execute(
                    "INSERT INTO tags (epc, first_seen, last_seen) VALUES (?,?,?) "
                    "ON CONFLICT(epc) DO NOTHING", (e.epc, now, now))
                tx.execute(
                    "UPDATE tags SET x=?, y=?, z=?, cx=?, cy=?, cz=?, region_cx=?, region_cy=?, "
                    "region_cz=?, converged_at=?, last_seen=?, site=?, track=?, "
                    "moved=?, "  # a run that finds the tag within its box confirms where it is
                    "moved_at=CASE WHEN ? THEN ? ELSE moved_at END WHERE epc=?",
                    (*e.position, *(finite_or_none(v) for v in e.interval),
                     *(finite_or_none(v) for v in e.region), now, now, site, track, int(is_moved),
                     is_moved, now, e.epc))
            tx.execute("UPDATE runs SET finished_at=?, total_distance_m=?, all_converged=? "
                       "WHERE id=?", (now, total_distance_m,
                                      None if all_converged is None else int(all_converged), run_id))
        return moved

    def acknowledge(self, epcs: Sequence[str]) -> list[str]:
        """Clear the moved flag of these tags (someone has seen them); returns those it cleared."""
        with self.engine.write() as tx:
            flagged = [epc for epc in epcs
                       if tx.execute("SELECT moved FROM tags WHERE epc=?", (epc,)) == [(1,)]]
            for epc in flagged:
                tx.execute("UPDATE tags SET moved=0 WHERE epc=?", (epc,))
        return flagged

    def tags(self, site: str | None = None, track: str | None = None) -> list[TagRecord]:
        """Every tag the inventory knows (last seen on ``site``/``track`` when given), by EPC."""
        where, params = _site_filter(site, track, "")
        with self.engine.read() as tx:
            rows = tx.execute("SELECT epc, x, y, z, cx, cy, cz, converged_at, moved, last_seen, site, "
                              f"track, region_cx, region_cy, region_cz, label FROM tags{where} "
                              f"ORDER BY epc", params)
        return [TagRecord(r[0], *r[1:8], bool(r[8]), r[9], r[10], r[11], tuple(r[12:15]), r[15])
                for r in rows]

    def history(self, epc: str) -> list[dict[str, Any]]:
        """Every stored estimate of one tag, oldest first, with the store and track of its run."""
        with self.engine.read() as tx:
            rows = tx.execute(
                f"SELECT {', '.join('e.' + c for c in ESTIMATE_COLUMNS if c != 'epc')}, r.site, "
                f"r.track FROM estimates e JOIN runs r ON r.id = e.run_id WHERE e.epc=? "
                f"ORDER BY e.t, e.id", (epc,))
            names = [c for c in ESTIMATE_COLUMNS if c != "epc"] + ["store", "track"]
        return [dict(zip(names, r, strict=True)) for r in rows]

    def runs(self) -> list[dict[str, Any]]:
        """Every run, newest first; ``finished_at`` is empty for a run that never finished."""
        with self.engine.read() as tx:
            rows = tx.execute("SELECT id, site, track, command, planner, started_at, finished_at, "
                              "total_distance_m, all_converged, settings FROM runs ORDER BY id DESC")
        names = ("id", "store", "track", "command", "planner", "started_at", "finished_at",
                 "total_distance_m", "all_converged", "settings")
        return [dict(zip(names, r, strict=True)) for r in rows]

    def export_csv(self, out: str | Path) -> int:
        """Write every estimate as CSV (``-`` for standard output); returns the row count."""
        with self.engine.read() as tx:
            rows = tx.execute(
                f"SELECT {', '.join('e.' + c for c in ESTIMATE_COLUMNS)}, r.site, r.track, g.label "
                f"FROM estimates e JOIN runs r ON r.id = e.run_id LEFT JOIN tags g ON g.epc = e.epc "
                f"ORDER BY e.t, e.id")
        at = ESTIMATE_COLUMNS.index("t")
        fh = sys.stdout if str(out) == "-" else open(out, "w", newline="")
        try:
            writer = csv.writer(fh)
            writer.writerow([*ESTIMATE_COLUMNS[:at + 1], "time", *ESTIMATE_COLUMNS[at + 1:], "store",
                             "track", "label"])
            for r in rows:
                values = [rounded_mm(v) if name in LENGTH_COLUMNS else v
                          for name, v in zip(ESTIMATE_COLUMNS, r, strict=False)]
                writer.writerow([*values[:at + 1], iso_time(r[at]), *values[at + 1:],
                                 *r[len(ESTIMATE_COLUMNS):]])
        finally:
            if fh is not sys.stdout:
                fh.close()
        return len(rows)

    def close(self) -> None:
        """Close the database."""
        self.engine.close()


def _site_filter(site: str | None, track: str | None, prefix: str) -> tuple[str, tuple]:
    clauses, params = [], []
    for column, value in (("site", site), ("track", track)):
        if value is not None:
            clauses.append(f"{prefix}{column}=?")
            params.append(value)
    return (" WHERE " + " AND ".join(clauses) if clauses else ""), tuple(params)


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
