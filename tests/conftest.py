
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


def _is_character_device(path: str) -> bool:
    import os
    import stat

    try:
        return stat.S_ISCHR(os.stat(path).st_mode)
    except OSError:
        return False


def pytest_sessionfinish(session, exitstatus):
    """The suite writes nothing outside its temporary folders: /dev/null is still the device.

    A test that replaced it (an atomic write onto ``--json /dev/null`` as root) fails
    the whole run here, after every test has run, with the fix to make.
    """
    if _is_character_device("/dev/null"):
        return
    session.exitstatus = pytest.ExitCode.TESTS_FAILED
    reporter = session.config.pluginmanager.get_plugin("terminalreporter")
    if reporter is not None:
        reporter.write_line("FAILED: /dev/null is no longer a character device after the suite: "
                            "a test replaced it (as root: rm /dev/null && mknod -m 666 /dev/null "
                            "c 1 3)", red=True)
