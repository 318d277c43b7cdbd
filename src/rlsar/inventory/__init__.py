"""The inventory: runs, tags and estimates in SQLite or PostgreSQL, and the web map over them.

:mod:`.store` is the inventory itself, :mod:`.records` what it hands out (a tag on
a track, a move), :mod:`.engines` the two databases,
:mod:`.schema` the tables and migrations, :mod:`.recorder` the session listener that
writes each scan, :mod:`.export` the CSV exports, :mod:`.web` the map for the shop floor.
"""

from rlsar.inventory.engines import LOCK_WAIT_S, is_postgres_url
from rlsar.inventory.recorder import InventoryRecorder
from rlsar.inventory.records import MoveRecord, TagRecord
from rlsar.inventory.schema import SCHEMA_V1, SCHEMA_VERSION
from rlsar.inventory.store import MOVED_MARGIN_M, Inventory, default_path

__all__ = ["LOCK_WAIT_S", "MOVED_MARGIN_M", "SCHEMA_V1", "SCHEMA_VERSION", "Inventory",
           "InventoryRecorder", "MoveRecord", "TagRecord", "default_path", "is_postgres_url"]
