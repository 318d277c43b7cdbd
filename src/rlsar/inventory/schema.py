"""The inventory's tables, as plain SQL that SQLite and PostgreSQL both run, and its migrations.

``{id}`` stands for each engine's auto-numbered key; ``DOUBLE PRECISION``
is a REAL in SQLite and a float8 in PostgreSQL. A new database is made at
version 1 and migrated, so both engines always take the same path.
"""

from __future__ import annotations

SCHEMA_VERSION = 3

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
}


def statements(script: str) -> list[str]:
    """The ``;``-separated statements of a script."""
    return [s.strip() for s in script.split(";") if s.strip()]
