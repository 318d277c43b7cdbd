"""The inventory map: every run, tag and estimate, so a store knows its items over time.

Every scan is committed as it arrives, one transaction each, so a crash loses
no finished scan and a killed run stays in the database unfinished
(``finished_at`` empty). Runs carry the store and track they ran on
(``[site]``). A tag's position belongs to the store and track whose run
localized it (a *placement*; each track measures in its own frame); a track
that heard a tag but never localized it lists it without a position. A tag
whose new converged estimate lies outside its previous region on that track
(the box that holds the tag, :mod:`rlsar.sar.confidence`) by more than
``MOVED_MARGIN_M`` has *moved*: an event with both places that stays open until
a later run confirms the new place or someone acknowledges it. A localized tag
that the track's latest complete runs did not hear is *missing*. ``cx``, ``cy``,
``cz`` keep the thesis' interval beside the region. The schema carries a version; older
databases are migrated on open, newer ones are refused.
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from rlsar.errors import InputDataError
from rlsar.inventory.engines import (
    PostgresEngine,
    SqliteEngine,
    Tx,
    is_postgres_url,
    retried_on_conflict,
)
from rlsar.inventory.records import (
    MISSING_AFTER_RUNS,
    MOVE_COLUMNS,
    MoveRecord,
    TagRecord,
    furniture_under,
    move_from_row,
)
from rlsar.inventory.schema import MIGRATIONS, SCHEMA_V1, SCHEMA_VERSION, statements
from rlsar.records.files import finite_or_none

if TYPE_CHECKING:  # the inventory commands load no localizer
    from rlsar.sar.estimate import TagEstimate

MOVED_MARGIN_M = 0.2  # [m] beyond the previous box, in any axis, a tag counts as moved
DEFAULT_STORE = "default"  # the store and the track of a run that names none
ESTIMATE_COLUMNS = ("run_id", "epc", "t", "step", "x", "y", "z", "cx", "cy", "cz", "dop", "converged",
                    "reads", "region_cx", "region_cy", "region_cz")


def default_path() -> Path:
    """``$RLSAR_DB``, else ``$XDG_DATA_HOME/rlsar/inventory.sqlite`` (``~/.local/share``)."""
    env = os.environ.get("RLSAR_DB")
    if env:
        return Path(env)
    base = os.environ.get("XDG_DATA_HOME") or str(Path.home() / ".local" / "share")
    return Path(base) / "rlsar" / "inventory.sqlite"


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
                for statement in statements(MIGRATIONS[v].format(id=self.engine.id_column)):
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

    @retried_on_conflict
    def start_run(self, command: str, *, planner: str | None = None, source: str | None = None,
                  settings: dict[str, Any] | None = None, store: str = DEFAULT_STORE,
                  track: str = DEFAULT_STORE, labels: dict[str, str] | None = None,
                  furniture: Sequence[dict[str, Any]] = ()) -> int:
        """Record the start of a run on one store's track; returns its id.

        ``labels`` names the items behind EPCs (a scene's ``items``); the tags
        keep them. ``furniture`` is the scene's boxes, which the map draws.
        """
        with self.engine.write() as tx:
            rows = tx.execute(
                "INSERT INTO runs (started_at, command, planner, source, settings, store, track, "
                "furniture) VALUES (?,?,?,?,?,?,?,?) RETURNING id",
                (time.time(), command, planner, source, json.dumps(settings) if settings else None,
                 store, track, json.dumps(list(furniture)) if furniture else None))
        run_id = int(rows[0][0])
        self._labels[run_id] = dict(labels or {})
        return run_id

    @retried_on_conflict
    def record(self, run_id: int, step: int, estimates: Sequence[TagEstimate],
               t: float | None = None) -> None:
        """Store one scan's estimates, committed at once; the tags that converged are placed."""
        now = time.time() if t is None else t
        rows = [(run_id, e.epc, now, step, *(e.position or (None, None, None)),
                 *(finite_or_none(v) for v in e.interval), finite_or_none(e.dop), int(e.converged),
                 e.reads, *(finite_or_none(v) for v in e.region))
                for e in estimates if e.reads > 0]
        with self.engine.write() as tx:
            store, track = tx.execute("SELECT store, track FROM runs WHERE id=?", (run_id,))[0]
            tx.executemany(f"INSERT INTO estimates ({', '.join(ESTIMATE_COLUMNS)}) "
                           f"VALUES ({','.join('?' * len(ESTIMATE_COLUMNS))})", rows)
            labels = self._labels.get(run_id, {})
            epcs = sorted({r[1] for r in rows})
            tx.executemany(
                "INSERT INTO tags (epc, first_seen, last_seen, label) VALUES (?,?,?,?) "
                "ON CONFLICT(epc) DO UPDATE SET last_seen=excluded.last_seen, "
                "label=COALESCE(excluded.label, tags.label)",
                [(epc, now, now, labels.get(epc)) for epc in epcs])
            tx.executemany(
                "INSERT INTO placements (store, track, epc, first_seen, last_seen, last_run) "
                "VALUES (?,?,?,?,?,?) ON CONFLICT(store, track, epc) DO UPDATE SET "
                "last_seen=excluded.last_seen, last_run=excluded.last_run",
                [(store, track, epc, now, now, run_id) for epc in epcs])
            self._place(tx, run_id, store, track, estimates, now)  # kept if the run is killed

    @retried_on_conflict
    def finish_run(self, run_id: int, estimates: Sequence[TagEstimate], *,
                   total_distance_m: float | None = None, all_converged: bool | None = None,
                   margin_m: float = MOVED_MARGIN_M, aborted: str | None = None) -> list[str]:
        """Close a run: place each converged tag not placed yet; returns the EPCs that moved in it.

        :meth:`record` places a tag at the scan it converges in, so a run whose
        process is killed keeps what it localized. ``aborted`` says why a run
        ended before it was done; its tags are placed all the same.
        """
        now = time.time()
        with self.engine.write() as tx:
            store, track = tx.execute("SELECT store, track FROM runs WHERE id=?", (run_id,))[0]
            self._place(tx, run_id, store, track, estimates, now, margin_m)
            tx.execute("UPDATE runs SET finished_at=?, total_distance_m=?, all_converged=?, "
                       "aborted=? WHERE id=?",
                       (now, total_distance_m, None if all_converged is None else int(all_converged),
                        aborted, run_id))
            rows = tx.execute("SELECT DISTINCT epc FROM moves WHERE to_run=? ORDER BY epc",
                              (run_id,))
        return [r[0] for r in rows]

    @staticmethod
    def _place(tx, run_id: int, store: str, track: str, estimates: Sequence[TagEstimate],
               now: float, margin_m: float = MOVED_MARGIN_M) -> None:
        """Place the converged tags this run has not placed yet on its track, and note moves.

        A tag moved when its new position lies outside the box of its previous
        position on the same track by more than ``margin_m`` in any axis (other
        tracks measure in other frames). A tag found within the box of an open
        move's new place confirms the move and clears it. Rows are locked in one
        order by every writer, tags then placements, by EPC: a scene's order
        deadlocked against another run's :meth:`record`.
        """
        converged = sorted((e for e in estimates if e.converged and e.position is not None),
                           key=lambda e: e.epc)
        tx.executemany("INSERT INTO tags (epc, first_seen, last_seen) VALUES (?,?,?) "
                       "ON CONFLICT(epc) DO UPDATE SET last_seen=excluded.last_seen",
                       [(e.epc, now, now) for e in converged])
        for e in converged:
            prev = tx.execute(
                "SELECT x, y, z, COALESCE(region_cx, cx), COALESCE(region_cy, cy), "
                "COALESCE(region_cz, cz), converged_run FROM placements "
                "WHERE store=? AND track=? AND epc=?", (store, track, e.epc))
            if prev and prev[0][6] == run_id:
                continue  # placed at the scan it converged in
            place = (store, track, e.epc)
            if prev and prev[0][0] is not None:
                is_moved = any(abs(e.position[axis] - prev[0][axis])
                               > (prev[0][3 + axis] or 0.0) / 2 + margin_m for axis in range(3))
                open_moves = ("UPDATE moves SET cleared_at=?, cleared_by=? WHERE store=? AND "
                              "track=? AND epc=? AND cleared_at IS NULL")
                if is_moved:
                    tx.execute(open_moves, (now, "moved again", *place))
                    tx.execute(
                        "INSERT INTO moves (epc, store, track, t, from_run, to_run, from_x, "
                        "from_y, from_z, to_x, to_y, to_z) VALUES (?,?,?,?,?,?,?,?,?,?,?,?)",
                        (e.epc, store, track, now, prev[0][6], run_id, *prev[0][:3], *e.position))
                else:  # found where it was (or where it moved to): the place is confirmed
                    tx.execute(open_moves, (now, f"run {run_id}", *place))
            tx.execute(
                "INSERT INTO placements (store, track, epc, first_seen, last_seen, last_run) "
                "VALUES (?,?,?,?,?,?) ON CONFLICT(store, track, epc) DO UPDATE SET "
                "last_seen=excluded.last_seen, last_run=excluded.last_run",
                (*place, now, now, run_id))
            tx.execute(
                "UPDATE placements SET x=?, y=?, z=?, cx=?, cy=?, cz=?, region_cx=?, "
                "region_cy=?, region_cz=?, converged_at=?, converged_run=? "
                "WHERE store=? AND track=? AND epc=?",
                (*e.position, *(finite_or_none(v) for v in e.interval),
                 *(finite_or_none(v) for v in e.region), now, run_id, *place))

    @retried_on_conflict
    def acknowledge(self, epcs: Sequence[str], store: str | None = None,
                    track: str | None = None) -> list[str]:
        """Clear the open moves of these tags (someone has seen them); returns the EPCs cleared.

        ``store`` and ``track`` limit it to one track's moves.
        """
        where, params = place_filter(store, track, "")
        now = time.time()
        cleared: list[str] = []
        with self.engine.write() as tx:
            for epc in epcs:
                clause = f"{where} AND " if where else " WHERE "
                rows = tx.execute(f"SELECT id FROM moves{clause}epc=? AND cleared_at IS NULL",
                                  (*params, epc))
                if rows:
                    tx.executemany("UPDATE moves SET cleared_at=?, cleared_by='ack' WHERE id=?",
                                   [(now, r[0]) for r in rows])
                    cleared.append(epc)
        return cleared

    def tags(self, store: str | None = None, track: str | None = None, *,
             missing_after: int = MISSING_AFTER_RUNS) -> list[TagRecord]:
        """Every tag on every track (or on ``store``/``track``), by EPC, store and track.

        A tag localized on a track and not heard in any of that track's
        ``missing_after`` latest complete runs (finished, not aborted) is
        missing: a run cut short proves nothing about what it did not hear.
        Each tag is named by the furniture its position lies on, from the
        track's newest scene, and carries where the region of the run that placed
        it was fitted (``[sar] region_source``: a simulation, or a site fit).
        """
        where, params = place_filter(store, track, "p.")
        open_moves = {(m.store, m.track, m.epc): m for m in self.moves(store, track)}
        cutoffs, furniture = self._track_context(store, track, missing_after)
        with self.engine.read() as tx:
            rows = tx.execute(
                "SELECT p.epc, p.x, p.y, p.z, p.cx, p.cy, p.cz, p.converged_at, p.last_seen, "
                "p.store, p.track, p.region_cx, p.region_cy, p.region_cz, g.label, p.first_seen, "
                f"p.converged_run FROM placements p LEFT JOIN tags g ON g.epc = p.epc{where} "
                "ORDER BY p.epc, p.store, p.track", params)
        sources = self._region_sources({r[16] for r in rows if r[16] is not None})
        out = []
        for r in rows:
            place = (r[9], r[10])
            cutoff = cutoffs.get(place)
            missing = r[1] is not None and cutoff is not None and r[8] < cutoff
            out.append(TagRecord(*r[0:11], tuple(r[11:14]), r[14], r[15],
                                 open_moves.get((*place, r[0])), missing,
                                 furniture_under(r[1], r[2], furniture.get(place, ())),
                                 sources.get(r[16])))
        return out

    def _region_sources(self, run_ids: set[int]) -> dict[int, str]:
        """Where each run's region was fitted, from the settings it kept (older runs: none)."""
        ids = sorted(run_ids)
        with self.engine.read() as tx:
            rows = tx.execute(f"SELECT id, settings FROM runs WHERE id IN "
                              f"({','.join('?' * len(ids))})", ids) if ids else []
        sources = {int(i): (json.loads(k) if k else {}).get("sar", {}).get("region_source")
                   for i, k in rows}
        return {i: v for i, v in sources.items() if isinstance(v, str)}

    def _track_context(self, store: str | None, track: str | None, missing_after: int
                       ) -> tuple[dict[tuple[str, str], float], dict[tuple[str, str], list]]:
        """Per track: the start of its ``missing_after``-th latest complete run, and its furniture."""
        where, params = place_filter(store, track, "r.")
        also = " AND " if where else " WHERE "
        with self.engine.read() as tx:
            starts = tx.execute(f"SELECT r.store, r.track, r.started_at FROM runs r{where}{also}"
                                "r.finished_at IS NOT NULL AND r.aborted IS NULL "
                                "ORDER BY r.started_at DESC", params)
            scenes = tx.execute(
                f"SELECT r.store, r.track, r.furniture FROM runs r{where}{also}r.id = "
                "(SELECT MAX(o.id) FROM runs o WHERE o.store = r.store AND o.track = r.track "
                "AND o.furniture IS NOT NULL)", params)
        cutoffs: dict[tuple[str, str], float] = {}
        counts: dict[tuple[str, str], int] = {}
        for s, t, started in starts:
            counts[(s, t)] = counts.get((s, t), 0) + 1
            if counts[(s, t)] == missing_after:
                cutoffs[(s, t)] = started
        return cutoffs, {(s, t): json.loads(f) for s, t, f in scenes}

    def moves(self, store: str | None = None, track: str | None = None, *,
              open_only: bool = True) -> list[MoveRecord]:
        """The moves on every track (or one), newest first; only those not yet cleared by default."""
        where, params = place_filter(store, track, "m.")
        if open_only:
            where += (" AND " if where else " WHERE ") + "m.cleared_at IS NULL"
        with self.engine.read() as tx:
            rows = tx.execute(f"SELECT {', '.join(MOVE_COLUMNS)} FROM moves m LEFT JOIN tags g "
                              f"ON g.epc = m.epc{where} ORDER BY m.t DESC, m.id DESC", params)
        return [move_from_row(r) for r in rows]

    def change_stamp(self) -> str:
        """A short text that changes whenever a scan, a run or a move is written (the map polls it)."""
        with self.engine.read() as tx:
            runs = tx.execute("SELECT COUNT(*), MAX(id), COUNT(finished_at) FROM runs")[0]
            scans = tx.execute("SELECT MAX(id) FROM estimates")[0]
            moves = tx.execute("SELECT COUNT(*), COUNT(cleared_at) FROM moves")[0]
        return "-".join(str(v) for v in (*runs, *scans, *moves))

    def history(self, epc: str) -> list[dict[str, Any]]:
        """Every stored estimate of one tag, oldest first, with the store and track of its run."""
        with self.engine.read() as tx:
            rows = tx.execute(
                f"SELECT {', '.join('e.' + c for c in ESTIMATE_COLUMNS if c != 'epc')}, r.store, "
                f"r.track FROM estimates e JOIN runs r ON r.id = e.run_id WHERE e.epc=? "
                f"ORDER BY e.t, e.id", (epc,))
            names = [c for c in ESTIMATE_COLUMNS if c != "epc"] + ["store", "track"]
        return [dict(zip(names, r, strict=True)) for r in rows]

    def runs(self) -> list[dict[str, Any]]:
        """Every run, newest first.

        ``finished_at`` is empty for a run that never finished (its process was killed);
        ``aborted`` says why a run that ended early did (None: it ran to its end).
        """
        with self.engine.read() as tx:
            rows = tx.execute("SELECT id, store, track, command, planner, started_at, finished_at, "
                              "total_distance_m, all_converged, settings, furniture, aborted "
                              "FROM runs ORDER BY id DESC")
        names = ("id", "store", "track", "command", "planner", "started_at", "finished_at",
                 "total_distance_m", "all_converged", "settings", "furniture", "aborted")
        return [dict(zip(names, r, strict=True)) for r in rows]

    def close(self) -> None:
        """Close the database."""
        self.engine.close()


def place_filter(store: str | None, track: str | None, prefix: str) -> tuple[str, tuple]:
    """The WHERE clause that keeps one store (and track); empty when neither is given."""
    clauses, params = [], []
    for column, value in (("store", store), ("track", track)):
        if value is not None:
            clauses.append(f"{prefix}{column}=?")
            params.append(value)
    return (" WHERE " + " AND ".join(clauses) if clauses else ""), tuple(params)
