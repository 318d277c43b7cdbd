
import pytest

from tests.postgres import throwaway_server


@pytest.fixture(autouse=True)
def _private_inventory(tmp_path, monkeypatch):
    """Commands write their inventory under the test's own folder, never the user's."""
    monkeypatch.setenv("RLSAR_DB", str(tmp_path / "inventory.sqlite"))


@pytest.fixture(scope="session")
def postgres_server():
    """One real PostgreSQL server for the session; skips, with the reason, when none can start."""
    yield from throwaway_server("rlsar-pg-")


@pytest.fixture(params=["sqlite", "postgresql"])
def inventory_target(request, tmp_path):
    """An empty inventory on each engine: a SQLite path, or a fresh PostgreSQL database's URL."""
    if request.param == "sqlite":
        return str(tmp_path / "inv.sqlite")
    return request.getfixturevalue("postgres_server").new_database()
