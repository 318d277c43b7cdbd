import shutil
import tempfile
from pathlib import Path

import pytest

from tests.postgres import PostgresServer


@pytest.fixture(autouse=True)
def _private_inventory(tmp_path, monkeypatch):
    """Commands write their inventory under the test's own folder, never the user's."""
    monkeypatch.setenv("RLSAR_DB", str(tmp_path / "inventory.sqlite"))


@pytest.fixture(scope="session")
def postgres_server():
    """One real PostgreSQL server for the session; skips, with the reason, when none can start."""
    try:
        import psycopg  # noqa: F401 - the postgres extra
    except ImportError as exc:
        pytest.skip(f"psycopg is not installed ({exc})")
    folder = Path(tempfile.mkdtemp(prefix="rlsar-pg-"))  # not under pytest's 0700 root: the server
    try:                                                 # runs as the postgres user
        server = PostgresServer(folder)
    except (RuntimeError, OSError) as exc:
        shutil.rmtree(folder, ignore_errors=True)
        pytest.skip(f"no PostgreSQL server could start here: {exc}")
    yield server
    server.stop()
    shutil.rmtree(folder, ignore_errors=True)


@pytest.fixture(params=["sqlite", "postgresql"])
def inventory_target(request, tmp_path):
    """An empty inventory on each engine: a SQLite path, or a fresh PostgreSQL database's URL."""
    if request.param == "sqlite":
        return str(tmp_path / "inv.sqlite")
    return request.getfixturevalue("postgres_server").new_database()
