"""The inventory's tables, as plain SQL that SQLite and PostgreSQL both run, and its migrations.

``{id}`` stands for each engine's auto-numbered key (in the migrations too); ``DOUBLE PRECISION``
is a REAL in SQLite and a float8 in PostgreSQL. A new database is made at
version 1 and migrated, so both engines always take the same path.
"""

from __future__ import annotations

SCHEMA_VERSION = 5

SCHEMA_V1 = """
CREATE TABLE meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE runs (
    id {id}, started_at DOUBLE PRECISION NOT NULL, finished_at DOUBLE PRECISION,
    command TEXT NOT NULL, planner TEXT, source TEXT, settings TEXT,
    total_distance_m DOUBLE PRECISION, all_converged INTEGER);
CREATE TABLE tags (
    epc TEXT PRIMARY KEY, first_seen DOUBLE PRECISION NOT NULL, last_seen DOUBLE PRECISION NOT NULL,
    x DOUBLE PRECISION, y DOUBLE PRECISION, z DOUBLE PRECISION, cx DOUBLE PRECISION,
    cy DOUBLE PRECISION, cz DOUBLE PRECISION, converged_at DOUBLE PRECISION,
    moved INTEGER NOT NULL DEFAULT 0, moved_at DOUBLE PRECISION);
CREATE TABLE estimates (
    id {id}, run_id INTEGER NOT NULL REFERENCES runs(id), epc TEXT NOT NULL,
    t DOUBLE PRECISION NOT NULL, step INTEGER NOT NULL, x DOUBLE PRECISION, y DOUBLE PRECISION,
    z DOUBLE PRECISION, cx DOUBLE PRECISION, cy DOUBLE PRECISION, cz DOUBLE PRECISION,
    dop DOUBLE PRECISION, converged INTEGER NOT NULL, reads INTEGER NOT NULL);
CREATE INDEX estimates_by_tag ON estimates (epc, t);
"""

MIGRATIONS: dict[int, str] = {  # version → SQL that brings a database from version - 1
    2: """
ALTER TABLE estimates ADD COLUMN region_cx DOUBLE PRECISION;
ALTER TABLE estimates ADD COLUMN region_cy DOUBLE PRECISION;
ALTER TABLE estimates ADD COLUMN region_cz DOUBLE PRECISION;
ALTER TABLE tags ADD COLUMN region_cx DOUBLE PRECISION;
ALTER TABLE tags ADD COLUMN region_cy DOUBLE PRECISION;
ALTER TABLE tags ADD COLUMN region_cz DOUBLE PRECISION;
""",
    3: """
ALTER TABLE runs ADD COLUMN site TEXT NOT NULL DEFAULT 'default';
ALTER TABLE runs ADD COLUMN track TEXT NOT NULL DEFAULT 'default';
ALTER TABLE tags ADD COLUMN site TEXT;
ALTER TABLE tags ADD COLUMN track TEXT;
ALTER TABLE tags ADD COLUMN label TEXT;
CREATE INDEX runs_by_site ON runs (site, track);
""",
    # A position belongs to the store and track whose run measured it (each track has its own
    # frame); a move is an event with both places; the scene's furniture is kept with each run.
    4: """
CREATE TABLE placements (
    store TEXT NOT NULL, track TEXT NOT NULL, epc TEXT NOT NULL,
    first_seen DOUBLE PRECISION NOT NULL, last_seen DOUBLE PRECISION NOT NULL, last_run INTEGER,
    x DOUBLE PRECISION, y DOUBLE PRECISION, z DOUBLE PRECISION, cx DOUBLE PRECISION,
    cy DOUBLE PRECISION, cz DOUBLE PRECISION, region_cx DOUBLE PRECISION,
    region_cy DOUBLE PRECISION, region_cz DOUBLE PRECISION, converged_at DOUBLE PRECISION,
    converged_run INTEGER, PRIMARY KEY (store, track, epc));
INSERT INTO placements (store, track, epc, first_seen, last_seen, x, y, z, cx, cy, cz, region_cx,
    region_cy, region_cz, converged_at)
    SELECT COALESCE(site, 'default'), COALESCE(track, 'default'), epc, first_seen, last_seen, x, y,
    z, cx, cy, cz, region_cx, region_cy, region_cz, converged_at FROM tags;
CREATE TABLE moves (
    id {id}, epc TEXT NOT NULL, store TEXT NOT NULL, track TEXT NOT NULL,
    t DOUBLE PRECISION NOT NULL, from_run INTEGER, to_run INTEGER, from_x DOUBLE PRECISION,
    from_y DOUBLE PRECISION, from_z DOUBLE PRECISION, to_x DOUBLE PRECISION,
    to_y DOUBLE PRECISION, to_z DOUBLE PRECISION, cleared_at DOUBLE PRECISION, cleared_by TEXT);
CREATE INDEX moves_by_place ON moves (store, track, epc);
INSERT INTO moves (epc, store, track, t, to_x, to_y, to_z)
    SELECT epc, COALESCE(site, 'default'), COALESCE(track, 'default'), COALESCE(moved_at, last_seen),
    x, y, z FROM tags WHERE moved = 1;
ALTER TABLE runs RENAME COLUMN site TO store;
ALTER TABLE runs ADD COLUMN furniture TEXT;
""" + "".join(f"ALTER TABLE tags DROP COLUMN {column};\n" for column in (
        "x", "y", "z", "cx", "cy", "cz", "region_cx", "region_cy", "region_cz", "converged_at",
        "moved", "moved_at", "site", "track")),
    # why a run ended before it was done (the edge lost, Ctrl-C); NULL: it ran to its end
    5: "ALTER TABLE runs ADD COLUMN aborted TEXT;\n",
}


def statements(script: str) -> list[str]:
    """The ``;``-separated statements of a script."""
    return [s.strip() for s in script.split(";") if s.strip()]
