import pytest


@pytest.fixture(autouse=True)
def _private_inventory(tmp_path, monkeypatch):
    """Commands write their inventory under the test's own folder, never the user's."""
    monkeypatch.setenv("RLSAR_DB", str(tmp_path / "inventory.sqlite"))
