"""The inventory as CSV: every stored estimate, or the current stock (one row per tag and track)."""

from __future__ import annotations

import csv
import io
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from rlsar.inventory.records import LENGTH_COLUMNS, STATES, TagRecord, iso_time, rounded_mm
from rlsar.inventory.store import ESTIMATE_COLUMNS, Inventory, place_filter
from rlsar.records.files import atomic_path

STOCK_HEADER = ("epc", "item", "store", "track", "state", "on", "x", "y", "z", "region_cx",
                "region_cy", "region_cz", "localized_at", "last_heard")


def stock_row(t: TagRecord) -> list[Any]:
    """A tag's row of the current-stock CSV (``STOCK_HEADER``): metres to the millimetre, ISO times."""
    return [t.epc, t.label or "", t.store, t.track, t.state, t.on or "",
            *(rounded_mm(v) for v in (t.x, t.y, t.z, *t.region)), iso_time(t.converged_at),
            iso_time(t.last_seen)]


def stock_rows(tags: Sequence[TagRecord]) -> list[list[Any]]:
    """The current stock, missing items first, then moved, localized and seen, each by item."""
    return [stock_row(t) for t in sorted(tags, key=lambda t: (STATES.index(t.state), t.label or "",
                                                              t.epc, t.store, t.track))]


def estimate_rows(inv: Inventory, store: str | None = None,
                  track: str | None = None) -> tuple[list[str], list[list[Any]]]:
    """Every stored estimate (of ``store``/``track``), oldest first: the header and the rows."""
    where, params = place_filter(store, track, "r.")
    with inv.engine.read() as tx:
        rows = tx.execute(
            f"SELECT {', '.join('e.' + c for c in ESTIMATE_COLUMNS)}, r.store, r.track, g.label "
            f"FROM estimates e JOIN runs r ON r.id = e.run_id LEFT JOIN tags g ON g.epc = e.epc"
            f"{where} ORDER BY e.t, e.id", params)
    at = ESTIMATE_COLUMNS.index("t")
    header = [*ESTIMATE_COLUMNS[:at + 1], "time", *ESTIMATE_COLUMNS[at + 1:], "store", "track",
              "label"]
    table = []
    for r in rows:
        values = [rounded_mm(v) if name in LENGTH_COLUMNS else v
                  for name, v in zip(ESTIMATE_COLUMNS, r, strict=False)]
        table.append([*values[:at + 1], iso_time(r[at]), *values[at + 1:],
                      *r[len(ESTIMATE_COLUMNS):]])
    return header, table


def csv_text(header: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    """A CSV table as text (what the map's download link serves)."""
    out = io.StringIO()
    writer = csv.writer(out)
    writer.writerow(header)
    writer.writerows(rows)
    return out.getvalue()


def write_csv(out: str | Path, header: Sequence[str], rows: Sequence[Sequence[Any]]) -> None:
    """A CSV table to ``out`` (``-``: standard output), a file written whole or not at all."""
    if str(out) == "-":
        sys.stdout.write(csv_text(header, rows))
        return
    with atomic_path(out) as tmp, open(tmp, "w", newline="") as fh:
        fh.write(csv_text(header, rows))
