"""A real PostgreSQL server for tests: the server binaries (initdb, pg_ctl) in a temporary folder.

As root, the server runs as the ``postgres`` user (PostgreSQL refuses root).
Tests that need it skip, saying why, when no server binaries are on the machine.
"""

from __future__ import annotations

import glob
import os
import shutil
import socket
import subprocess
import tempfile
import time
from pathlib import Path


def server_binaries() -> Path | None:
    """The folder holding ``initdb`` and ``pg_ctl``, or None."""
    found = shutil.which("initdb")
    if found:
        return Path(found).parent
    candidates = sorted(glob.glob("/usr/lib/postgresql/*/bin/initdb"))
    return Path(candidates[-1]).parent if candidates else None


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class PostgresServer:
    """A throw-away server on 127.0.0.1; :meth:`new_database` gives a fresh database's URL."""

    def __init__(self, folder: Path) -> None:
        bins = server_binaries()
        if bins is None:
            raise RuntimeError("no PostgreSQL server binaries (initdb, pg_ctl) on this machine")
        self.folder, self.port = folder, _free_port()
        self.data = folder / "data"
        self._as = ["runuser", "-u", "postgres", "--"] if os.geteuid() == 0 else []
        if self._as:
            shutil.chown(folder, "postgres")
            folder.chmod(0o700)
        self.user = "postgres" if self._as else os.environ.get("USER", "postgres")
        self._run([str(bins / "initdb"), "-D", str(self.data), "-A", "trust", "-U", self.user,
                   "--no-sync", "-E", "UTF8"])
        self._pg_ctl = str(bins / "pg_ctl")
        self.start()
        self._count = 0

    def start(self) -> None:
        """Start (or start again, after :meth:`stop`) the server on its port."""
        self._run([self._pg_ctl, "-D", str(self.data), "-w", "-t", "60", "-l",
                   str(self.folder / "log"), "-o", f"-p {self.port} -k {self.folder} "
                   f"-c listen_addresses=127.0.0.1 -c fsync=off -c max_connections=200", "start"])

    def require_password(self, role: str, password: str) -> None:
        """A login role that must give ``password`` (scram-sha-256); every other role stays trusted."""
        import psycopg

        with psycopg.connect(self.url, autocommit=True) as conn:
            conn.execute(f"CREATE ROLE \"{role}\" LOGIN PASSWORD '{password}'")
        hba = self.data / "pg_hba.conf"
        rule = f"host all {role} 127.0.0.1/32 scram-sha-256\n"
        self._run(["bash", "-c", f"printf '%s' '{rule}' | cat - {hba} > {hba}.new && mv {hba}.new {hba}"])
        self._run([self._pg_ctl, "-D", str(self.data), "reload"])

    def _run(self, args: list[str]) -> None:
        done = subprocess.run(self._as + args, capture_output=True, text=True, timeout=120)
        if done.returncode != 0:
            raise RuntimeError(f"{args[0]} failed: {done.stderr.strip() or done.stdout.strip()}")

    @property
    def url(self) -> str:
        """The server's maintenance database."""
        return f"postgresql://{self.user}@127.0.0.1:{self.port}/postgres"

    def new_database(self) -> str:
        """A new, empty database; its URL."""
        import psycopg

        self._count += 1
        name = f"rlsar_test_{self._count}_{int(time.time() * 1000) % 100000}"
        with psycopg.connect(self.url, autocommit=True) as conn:
            conn.execute(f'CREATE DATABASE "{name}"')
        return f"postgresql://{self.user}@127.0.0.1:{self.port}/{name}"

    def stop(self) -> None:
        """Stop the server (fast shutdown)."""
        subprocess.run(self._as + [self._pg_ctl, "-D", str(self.data), "-m", "fast", "stop"],
                       capture_output=True, timeout=60)


def throwaway_server(prefix: str):
    """Start a server in a new folder and yield it; skip, saying why, when none can start.

    A generator for fixtures: the server stops and its folder goes when the fixture ends.
    The folder is not under pytest's 0700 root: the server runs as the postgres user.
    """
    import pytest

    pytest.importorskip("psycopg", reason="the postgres extra is not installed")
    folder = Path(tempfile.mkdtemp(prefix=prefix))
    try:
        server = PostgresServer(folder)
    except (RuntimeError, OSError) as exc:
        shutil.rmtree(folder, ignore_errors=True)
        pytest.skip(f"no PostgreSQL server could start here: {exc}")
    try:
        yield server
    finally:
        server.stop()
        shutil.rmtree(folder, ignore_errors=True)
