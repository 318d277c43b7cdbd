"""The two database engines behind the inventory: SQLite (embedded) and PostgreSQL (shared).

Both take the same plain SQL with ``?`` placeholders and give one transaction
per write. SQLite runs in WAL mode and a writer takes the lock at the start of
its transaction (``BEGIN IMMEDIATE``); PostgreSQL is reached through psycopg 3
and its connection pool (the ``rlsar[postgres]`` extra), and schema changes
are serialised by an advisory lock, so many processes may open a new database
at once on either engine.
"""

from __future__ import annotations

import functools
import logging
import os
import sqlite3
import time
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any
from urllib.parse import quote, urlsplit, urlunsplit

from rlsar.errors import InputDataError, optional_import

LOCK_WAIT_S = 30.0  # [s] a write waits this long for another writer's lock before it gives up
CONNECT_WAIT_S = 3.0  # [s] a PostgreSQL server that does not answer within this is an error
DOWN_RETRY_S = 5.0  # [s] after a lost server, reads fail at once for this long unless it is back
POOL_SIZE = 4  # connections a process keeps to PostgreSQL
SCHEMA_LOCK_KEY = 7_143_311  # the advisory lock that serialises schema changes on PostgreSQL
CONFLICT_TRIES = 4  # a write that PostgreSQL chose as a deadlock's victim is run this many times


class WriteConflict(InputDataError):
    """PostgreSQL rolled a write back to break a deadlock (or a serialization failure): run it again."""


def retried_on_conflict(method):
    """Run an inventory write again, whole, when the server rolled it back to break a deadlock."""
    @functools.wraps(method)
    def again(self, *args, **kwargs):
        for attempt in range(CONFLICT_TRIES):
            try:
                return method(self, *args, **kwargs)
            except WriteConflict as exc:
                if attempt == CONFLICT_TRIES - 1:
                    raise WriteConflict(f"{exc} (tried {CONFLICT_TRIES} times)") from None
                time.sleep(0.05 * (attempt + 1))
        raise AssertionError("unreachable")
    return again


class Tx:
    """One open transaction: ``execute`` returns the rows (if any)."""

    def __init__(self, cursor: Any, placeholder: str) -> None:
        self._cursor = cursor
        self._placeholder = placeholder

    def _sql(self, sql: str) -> str:
        return sql if self._placeholder == "?" else sql.replace("?", self._placeholder)

    def execute(self, sql: str, params: Sequence[Any] = ()) -> list[tuple]:
        """Run one statement; its rows, or ``[]``."""
        self._cursor.execute(self._sql(sql), tuple(params))
        return list(self._cursor.fetchall()) if self._cursor.description else []

    def executemany(self, sql: str, rows: Sequence[Sequence[Any]]) -> None:
        """Run one statement for every row."""
        if rows:
            self._cursor.executemany(self._sql(sql), [tuple(r) for r in rows])

    def columns(self) -> list[str]:
        """The column names of the last query."""
        return [d[0] for d in self._cursor.description or ()]


class SqliteEngine:
    """An inventory file: WAL mode, one writer at a time, readers never blocked."""

    name = "sqlite"
    id_column = "INTEGER PRIMARY KEY"

    def __init__(self, path: Path, *, readonly: bool = False) -> None:
        self.path = path
        self.where = str(path)
        if readonly:
            self.db = self._open_readonly()
            return
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            why = ("a file of that name is in the way" if isinstance(exc, FileExistsError)
                   else exc.strerror)
            raise InputDataError(f"{path}: cannot make the inventory's folder ({why}); "
                                 f"give --db a file you may write, or --no-db") from None
        try:
            self.db = sqlite3.connect(path, timeout=LOCK_WAIT_S, isolation_level=None,
                                      check_same_thread=False)
            self.db.execute("PRAGMA journal_mode=WAL")
        except sqlite3.OperationalError as exc:
            raise InputDataError(self.locked(exc)) from None
        except sqlite3.DatabaseError as exc:
            raise InputDataError(f"{path}: not an rlsar inventory ({exc})") from None

    def _open_readonly(self) -> sqlite3.Connection:
        """Open for reading only: nothing is created, migrated or written.

        A WAL database opened read-only needs its ``-shm`` file; where the
        folder is read-only too (a read-only mount, an archive) and that file
        cannot be made, the database is opened as immutable: no process can
        be writing a WAL beside it then.
        """
        if not self.path.is_file():
            raise InputDataError(f"{self.path}: no inventory here")
        uri = f"file:{quote(str(self.path.resolve()))}?mode=ro"
        for suffix in ("", "&immutable=1"):
            db = sqlite3.connect(uri + suffix, uri=True, timeout=LOCK_WAIT_S, check_same_thread=False)
            try:
                db.execute("SELECT name FROM sqlite_master").fetchall()
                return db
            except sqlite3.OperationalError:
                db.close()
                if suffix:
                    raise InputDataError(f"{self.path}: cannot read the inventory") from None
            except sqlite3.DatabaseError as exc:
                db.close()
                raise InputDataError(f"{self.path}: not an rlsar inventory ({exc})") from None
        raise AssertionError("unreachable")  # pragma: no cover

    def locked(self, exc: Exception) -> str:
        """The one line for a write that failed: a read-only file or folder, or a lock held too long."""
        code = getattr(exc, "sqlite_errorname", "")
        if code.startswith("SQLITE_FULL"):
            return (f"{self.where}: the inventory cannot be written: the disk is full ({exc}); "
                    f"free space, or give --db a file on another disk, or --no-db")
        if code.startswith("SQLITE_IOERR"):
            return (f"{self.where}: the inventory could not be written: the disk failed the write "
                    f"(full, or failing: {exc}); give --db a file on another disk, or --no-db")
        if code.startswith(("SQLITE_READONLY", "SQLITE_CANTOPEN", "SQLITE_PERM")):
            return (f"{self.where}: the inventory cannot be written here: the file or its folder "
                    f"is read-only ({exc}); give --db a file you may write, or --no-db")
        if code.startswith(("SQLITE_BUSY", "SQLITE_LOCKED")) or not code:
            return f"{self.where}: the inventory stayed busy for {LOCK_WAIT_S:.0f} s ({exc})"
        return f"{self.where}: the inventory could not be written ({exc})"

    @contextmanager
    def write(self, *, schema: bool = False) -> Iterator[Tx]:
        """One transaction holding the write lock from its start."""
        try:
            self.db.execute("BEGIN IMMEDIATE")
        except sqlite3.OperationalError as exc:
            raise InputDataError(self.locked(exc)) from None
        try:
            yield Tx(self.db.cursor(), "?")
            self.db.execute("COMMIT")
        except sqlite3.OperationalError as exc:
            self._rollback()
            raise InputDataError(self.locked(exc)) from None
        except sqlite3.DatabaseError as exc:
            self._rollback()
            raise InputDataError(f"{self.where}: not an rlsar inventory ({exc})") from None
        except BaseException:
            self._rollback()
            raise

    def _rollback(self) -> None:
        """Undo the open transaction; one that a failed write already ended needs nothing."""
        try:
            self.db.execute("ROLLBACK")
        except sqlite3.Error:
            pass  # SQLite ends a transaction itself on a full disk or an I/O error

    @contextmanager
    def read(self) -> Iterator[Tx]:
        """A cursor for queries."""
        try:
            yield Tx(self.db.cursor(), "?")
        except sqlite3.DatabaseError as exc:
            raise InputDataError(f"{self.where}: cannot read the inventory ({exc})") from None

    def tables(self, tx: Tx) -> set[str]:
        """The tables in the database."""
        return {r[0] for r in tx.execute("SELECT name FROM sqlite_master WHERE type='table'")}

    def close(self) -> None:
        """Close the file."""
        self.db.close()


class PostgresEngine:
    """A PostgreSQL inventory shared by many tracks and stores, through a psycopg connection pool."""

    name = "postgresql"
    id_column = "BIGINT GENERATED BY DEFAULT AS IDENTITY PRIMARY KEY"

    def __init__(self, url: str, *, readonly: bool = False) -> None:
        psycopg = optional_import("psycopg", "a PostgreSQL inventory")
        ConnectionPool = optional_import("psycopg_pool", "a PostgreSQL inventory").ConnectionPool
        self._psycopg = psycopg
        self.where = _without_password(url)
        self._down_at: float | None = None  # [s, monotonic] when the server was last found lost
        # the pool logs every failed reconnection at WARNING: rlsar says it once, in one line
        logging.getLogger("psycopg.pool").setLevel(logging.CRITICAL)
        options = "-c default_transaction_read_only=on" if readonly else ""
        kwargs = {"options": options, "connect_timeout": int(CONNECT_WAIT_S)}
        try:  # one plain connection first: its error names the cause, the pool's only a timeout
            psycopg.connect(url, **kwargs).close()
        except psycopg.Error as exc:
            raise InputDataError(f"{self.where}: cannot connect to the PostgreSQL inventory: "
                                 f"{connect_failure(exc)}") from None
        self.pool = ConnectionPool(url, min_size=1, max_size=POOL_SIZE, open=False, kwargs=kwargs)
        try:
            self.pool.open(wait=True, timeout=CONNECT_WAIT_S)
        except Exception as exc:
            self.pool.close()
            raise InputDataError(f"{self.where}: cannot connect to the PostgreSQL inventory "
                                 f"({_first_line(exc)})") from None

    def locked(self, exc: Exception) -> str:
        """The one line for a lock held past ``LOCK_WAIT_S`` or a failed statement."""
        return f"{self.where}: the inventory stayed busy for {LOCK_WAIT_S:.0f} s ({_first_line(exc)})"

    @contextmanager
    def write(self, *, schema: bool = False) -> Iterator[Tx]:
        """One transaction; with ``schema``, it holds the lock that serialises schema changes."""
        with self._connection() as conn, conn.transaction():
            cur = conn.cursor()
            cur.execute(f"SET LOCAL lock_timeout = '{int(LOCK_WAIT_S * 1000)}ms'")
            if schema:
                cur.execute("SELECT pg_advisory_xact_lock(%s)", (SCHEMA_LOCK_KEY,))
            yield Tx(cur, "%s")

    @contextmanager
    def read(self) -> Iterator[Tx]:
        """A cursor for queries, in a read-only transaction.

        Reads and writes wait at most ``CONNECT_WAIT_S`` for a connection; after
        a lost server they fail at once for ``DOWN_RETRY_S`` unless the pool has
        reconnected meanwhile, so a page polling a stopped server is answered
        promptly and recovers by itself.
        """
        with self._connection() as conn:
            yield Tx(conn.cursor(), "%s")

    @contextmanager
    def _connection(self) -> Iterator[Any]:
        """A pooled connection, every failure one line: a lost server, a held lock, a bad statement."""
        psycopg = self._psycopg
        self._refuse_while_down()
        try:
            with self.pool.connection(timeout=CONNECT_WAIT_S) as conn:
                yield conn
            self._down_at = None
        except psycopg.errors.LockNotAvailable as exc:
            raise InputDataError(self.locked(exc)) from None
        except (psycopg.errors.DeadlockDetected, psycopg.errors.SerializationFailure) as exc:
            raise WriteConflict(f"{self.where}: a deadlock with another writer, rolled back by "
                                f"the server ({_first_line(exc)})") from None
        except psycopg.OperationalError as exc:
            self._down_at = time.monotonic()
            raise InputDataError(f"{self.where}: lost the PostgreSQL inventory ({_first_line(exc)})"
                                 ) from None
        except psycopg.DatabaseError as exc:
            raise InputDataError(f"{self.where}: {_first_line(exc)}") from None

    def _refuse_while_down(self) -> None:
        """Fail at once while the server was lost less than DOWN_RETRY_S ago and is not back."""
        if (self._down_at is not None and time.monotonic() - self._down_at < DOWN_RETRY_S
                and not self.pool.get_stats().get("pool_available", 0)):
            raise InputDataError(f"{self.where}: lost the PostgreSQL inventory (still unreachable; "
                                 f"retrying)")

    def tables(self, tx: Tx) -> set[str]:
        """The tables in the connection's schema."""
        rows = tx.execute("SELECT table_name FROM information_schema.tables "
                          "WHERE table_schema = current_schema()")
        return {r[0] for r in rows}

    def close(self) -> None:
        """Close the pool."""
        self.pool.close()


def is_postgres_url(target: str | os.PathLike | None) -> bool:
    """Whether ``--db`` names a PostgreSQL server rather than a file."""
    return isinstance(target, str) and target.startswith(("postgresql://", "postgres://"))


def connect_failure(exc: Exception) -> str:
    """The cause of a failed PostgreSQL connection, said once with what to do about it."""
    text = str(exc)
    if "password authentication failed" in text or "authentication failed" in text:
        user = text.split('for user "', 1)[-1].split('"', 1)[0] if 'for user "' in text else "?"
        return (f"authentication failed for user {user}: check the user and password in the URL "
                f"(or ~/.pgpass)")
    if "no password supplied" in text:
        return "the server wants a password: give it in the URL (or ~/.pgpass)"
    if "does not exist" in text and "database" in text:
        name = text.split('database "', 1)[-1].split('"', 1)[0]
        return f"database {name} does not exist on the server: create it (createdb {name})"
    if "Connection refused" in text:
        return "connection refused: is the server running and listening on that host and port?"
    if "resolve host" in text or "translate host name" in text:
        return "unknown host: check the host name in the URL"
    if "timeout expired" in text or "timed out" in text:
        return f"no answer within {CONNECT_WAIT_S:g} s: check the host, the port and any firewall"
    return _first_line(exc)


def _without_password(url: str) -> str:
    parts = urlsplit(url)
    if parts.password is None:
        return url
    netloc = parts.netloc.replace(f":{parts.password}@", ":***@")
    return urlunsplit(parts._replace(netloc=netloc))


def _first_line(exc: Exception) -> str:
    text = str(exc).strip() or type(exc).__name__
    return text.splitlines()[0]
