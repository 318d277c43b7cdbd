"""The inventory: runs, tags and estimates in SQLite or PostgreSQL, and the web map over them.

:mod:`.store` is the inventory itself, :mod:`.records` what it hands out (a tag on
a track, a move), :mod:`.engines` the two databases,
:mod:`.schema` the tables and migrations, :mod:`.recorder` the session listener that
writes each scan, :mod:`.export` the CSV exports, :mod:`.web` the map for the shop floor.

The names below load on first use: a command that only needs a constant of
:mod:`.records` (``rlsar localize --no-db``) does not load the databases.
"""

from __future__ import annotations

import importlib
from typing import Any

_LAZY = {  # public name → the module that defines it
    "LOCK_WAIT_S": "engines", "is_postgres_url": "engines", "InventoryRecorder": "recorder",
    "MoveRecord": "records", "TagRecord": "records", "SCHEMA_V1": "schema",
    "SCHEMA_VERSION": "schema", "MOVED_MARGIN_M": "store", "Inventory": "store",
    "default_path": "store",
}
__all__ = sorted(_LAZY)


def __getattr__(name: str) -> Any:
    if name not in _LAZY:
        raise AttributeError(f"module 'rlsar.inventory' has no attribute {name!r}")
    value = getattr(importlib.import_module(f"rlsar.inventory.{_LAZY[name]}"), name)
    globals()[name] = value
    return value
