"""What the inventory hands out: a tag on a track, a move, and lengths and times as the API gives them."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from datetime import UTC, datetime
from typing import Any

LENGTH_COLUMNS = frozenset(("x", "y", "z", "cx", "cy", "cz", "region_cx", "region_cy", "region_cz"))
MM_DIGITS = 3  # [m] positions and sizes are given to the millimetre in the API and the export
MISSING_AFTER_RUNS = 1  # a localized tag not heard in this many of its track's latest runs is missing
ON_FURNITURE_MARGIN_M = 0.05  # [m] a tag this far outside a box's footprint still lies on it
STATES = ("missing", "moved", "localized", "seen")  # the order a store wants them in


def rounded_mm(value: float | None) -> float | None:
    """A length [m] to the millimetre (None stays None)."""
    return None if value is None else round(float(value), MM_DIGITS)


def iso_time(t: float | None) -> str | None:
    """Unix seconds as ISO 8601 in UTC (``2026-12-17T15:20:00Z``), None for None."""
    if t is None:
        return None
    return datetime.fromtimestamp(float(t), tz=UTC).strftime("%Y-%m-%dT%H:%M:%SZ")


@dataclass(frozen=True)
class MoveRecord:
    """A tag found outside the box it was last localized in on one track: where from, where to.

    It stays open until a later run on that track localizes the tag within
    its new box (``cleared_by`` "run N"), someone acknowledges it ("ack"), or
    the tag moves again ("moved again"). Moves migrated from schema 3 have
    no ``from`` position.
    """

    id: int
    epc: str
    store: str
    track: str
    t: float
    from_run: int | None
    to_run: int | None
    from_position: tuple[float | None, float | None, float | None]
    to_position: tuple[float | None, float | None, float | None]
    cleared_at: float | None = None
    cleared_by: str | None = None
    label: str | None = None


@dataclass(frozen=True)
class TagRecord:
    """A tag on one store's track: its latest position measured there, if any, and its open move.

    ``x``, ``y``, ``z`` are in that track's frame and ``None`` for a tag the
    track heard but never localized.
    """

    epc: str
    x: float | None
    y: float | None
    z: float | None
    cx: float | None
    cy: float | None
    cz: float | None
    converged_at: float | None
    last_seen: float
    store: str
    track: str
    region: tuple[float | None, float | None, float | None] = (None, None, None)
    label: str | None = None
    first_seen: float | None = None
    move: MoveRecord | None = None
    missing: bool = False
    on: str | None = None
    region_source: str | None = None

    @property
    def state(self) -> str:
        """One word for the tag here: missing, moved, localized or seen (heard, never localized)."""
        if self.missing:
            return "missing"
        if self.moved:
            return "moved"
        return "localized" if self.localized else "seen"

    @property
    def moved(self) -> bool:
        """An open move: the tag was found away from where it was before, and nobody has cleared it."""
        return self.move is not None

    @property
    def localized(self) -> bool:
        """This track has measured the tag's position."""
        return self.x is not None


def tag_json(t: TagRecord) -> dict[str, Any]:
    """A tag on a track as the API and `inventory list --json` give it: millimetres, ISO times."""
    region = t.region if t.region[0] is not None else (t.cx, t.cy, t.cz)
    return {"epc": t.epc, "label": t.label, "x": rounded_mm(t.x), "y": rounded_mm(t.y),
            "z": rounded_mm(t.z), "region": [rounded_mm(v) for v in region],
            "interval": [rounded_mm(v) for v in (t.cx, t.cy, t.cz)],
            "state": t.state, "on": t.on, "localized": t.localized, "missing": t.missing,
            "region_source": t.region_source,
            "converged_at": t.converged_at,
            "converged_at_iso": iso_time(t.converged_at), "moved": t.moved,
            "move": move_json(t.move) if t.move is not None else None,
            "first_seen": t.first_seen, "first_seen_iso": iso_time(t.first_seen),
            "last_seen": t.last_seen, "last_seen_iso": iso_time(t.last_seen),
            "last_heard_iso": iso_time(t.last_seen), "store": t.store, "track": t.track}


def furniture_under(x: float | None, y: float | None,
                    furniture: Sequence[dict[str, Any]]) -> str | None:
    """The name of the furniture a position lies on (the smallest footprint holding it), if any.

    A footprint counts ``ON_FURNITURE_MARGIN_M`` wider on each side: a tag on
    a shelf's front edge is localized a few centimetres off it.
    """
    if x is None or y is None:
        return None
    best: tuple[float, str] | None = None
    for box in furniture:
        (x0, x1), (y0, y1) = box["x"], box["y"]
        m = ON_FURNITURE_MARGIN_M
        if x0 - m <= x <= x1 + m and y0 - m <= y <= y1 + m:
            area = (x1 - x0) * (y1 - y0)
            name = box.get("name") or box.get("kind")
            if name and (best is None or area < best[0]):
                best = (area, str(name))
    return None if best is None else best[1]


def move_json(m: MoveRecord) -> dict[str, Any]:
    """A move as the API gives it: millimetres, ISO times."""
    return {"id": m.id, "epc": m.epc, "label": m.label, "store": m.store, "track": m.track,
            "t": m.t, "t_iso": iso_time(m.t), "from_run": m.from_run, "to_run": m.to_run,
            "from": [rounded_mm(v) for v in m.from_position],
            "to": [rounded_mm(v) for v in m.to_position],
            "cleared_at": m.cleared_at, "cleared_at_iso": iso_time(m.cleared_at),
            "cleared_by": m.cleared_by}


MOVE_COLUMNS = ("m.id", "m.epc", "m.store", "m.track", "m.t", "m.from_run", "m.to_run", "m.from_x",
                "m.from_y", "m.from_z", "m.to_x", "m.to_y", "m.to_z", "m.cleared_at",
                "m.cleared_by", "g.label")


def move_from_row(r: Sequence[Any]) -> MoveRecord:
    """A move from a row of ``MOVE_COLUMNS``."""
    return MoveRecord(r[0], r[1], r[2], r[3], r[4], r[5], r[6], tuple(r[7:10]), tuple(r[10:13]),
                      r[13], r[14], r[15])
