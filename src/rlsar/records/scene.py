"""A scene (``scene.json``): tags with true positions, optional bounds, and furniture boxes."""

from __future__ import annotations

import difflib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from rlsar.errors import InputDataError
from rlsar.limits import MAX_COORDINATE_M
from rlsar.records.files import finite_number, load_json, write_json

Span = tuple[float, float]


@dataclass(frozen=True)
class SceneTag:
    """A tag in a scene: EPC, true position [m], and whether the antenna sees it."""

    epc: str
    x: float
    y: float
    z: float
    los: bool = True


@dataclass(frozen=True)
class FurnitureBox:
    """An axis-aligned piece of furniture [m]; a shelf also has the heights of its boards.

    The simulator reflects off the vertical sides of shelves and sofas
    (multipath), the twin draws each box as a point cloud, the map as a rectangle.
    """

    x: Span
    y: Span
    z: Span
    kind: str = ""
    name: str = ""
    levels: tuple[float, ...] = ()

    def top_m(self) -> float:
        """Height of the top surface [m] (a sofa's seat, not its back)."""
        return SOFA_SEAT_M if self.kind == "sofa" else float(self.z[1])


SOFA_SEAT_M = 0.45  # [m] height of a sofa's seat, where its tags lie
FURNITURE_KINDS = ("shelf", "rack", "sofa", "table", "counter", "other")  # "" too: no kind given
SCENE_KEYS = ("tags", "track", "region", "furniture", "name", "items")
TAG_KEYS = ("epc", "x", "y", "z", "los", "label")
FURNITURE_KEYS = ("kind", "name", "x", "y", "z", "levels")


def _refuse_near_misses(path: Path, where: str, given: Any, known: tuple[str, ...]) -> None:
    """Refuse a key that is a typo of a known one ("trak", "Z"); other extra keys are kept."""
    for key in given:
        if key in known or not isinstance(key, str):
            continue
        close = [k for k in known if k.lower() == key.lower()] or \
            difflib.get_close_matches(key, known, n=1, cutoff=0.75)
        if close:
            raise InputDataError(f"{path}: {where}key {key!r} is not a scene key: did you mean "
                                 f"{close[0]!r}? (known: {', '.join(known)})")


@dataclass(frozen=True)
class Scene:
    """A simulated or surveyed environment (``scene.json``, docs/formats.md).

    ``track`` and ``region`` are the bounds given in the file, or ``None``
    where the file leaves them to the configuration; ``furniture`` the boxes
    of the file's ``furniture`` list; ``extra`` keeps any other keys (a name,
    item labels, reflectors) so that a scene survives a round trip.
    """

    tags: tuple[SceneTag, ...]
    track: dict[str, Any] | None = None
    region: dict[str, Any] | None = None
    extra: dict[str, Any] = field(default_factory=dict)
    furniture: tuple[FurnitureBox, ...] = ()
    source: str = field(default="scene", compare=False)  # the file it came from, for messages

    @property
    def epcs(self) -> list[str]:
        """EPCs of the tags, in file order."""
        return [t.epc for t in self.tags]

    def positions(self) -> np.ndarray:
        """True tag positions, shape (n_tags, 3) [m]."""
        return np.array([[t.x, t.y, t.z] for t in self.tags], dtype=np.float64).reshape(-1, 3)


def read_scene(path: str | Path) -> Scene:
    """Read a ``scene.json``: tags with true positions, optional bounds, furniture and extras."""
    path = Path(path)
    return scene_from_dict(load_json(path, "scene"), path)


def _span(path: Path, where: str, key: str, value: Any) -> Span:
    if not (isinstance(value, list | tuple) and len(value) == 2):
        raise InputDataError(f"{path}: {where}.{key} must be [low, high]")
    lo, hi = (finite_number(path, where, key, v, MAX_COORDINATE_M) for v in value)
    if hi < lo:
        raise InputDataError(f"{path}: {where}.{key}: {hi} is below {lo}")
    return lo, hi


def _tags(path: Path, items: list[Any]) -> tuple[SceneTag, ...]:
    tags: list[SceneTag] = []
    seen: set[str] = set()
    for i, item in enumerate(items):
        where = f"tag {i + 1}"
        if not isinstance(item, dict):
            raise InputDataError(f"{path}: {where}: expected an object")
        _refuse_near_misses(path, f"{where}: ", item, TAG_KEYS)
        epc = item.get("epc")
        if not isinstance(epc, str) or not epc.strip():
            raise InputDataError(f"{path}: {where}: epc is missing or empty")
        if epc in seen:
            raise InputDataError(f"{path}: {where}: epc {epc} appears twice")
        seen.add(epc)
        for key in ("x", "y", "z"):
            if key not in item:
                raise InputDataError(f"{path}: {where}: missing key {key}")
        los = item.get("los", True)
        if not isinstance(los, bool):
            raise InputDataError(f"{path}: {where}: los must be true or false, got {los!r}")
        tags.append(SceneTag(epc.strip(), *(finite_number(path, where, k, item[k], MAX_COORDINATE_M)
                                            for k in "xyz"), los))
    return tuple(tags)


def _furniture(path: Path, items: Any) -> tuple[FurnitureBox, ...]:
    if not isinstance(items, list):
        raise InputDataError(f"{path}: furniture must be a list of boxes")
    boxes = []
    for i, item in enumerate(items):
        where = f"furniture {i + 1}"
        if not isinstance(item, dict):
            raise InputDataError(f"{path}: {where}: expected an object with x, y and z")
        for key in ("x", "y", "z"):
            if key not in item:
                raise InputDataError(f"{path}: {where}: missing key {key}")
        _refuse_near_misses(path, f"{where}: ", item, FURNITURE_KEYS)
        for key in ("kind", "name"):
            if not isinstance(item.get(key, ""), str):
                raise InputDataError(f"{path}: {where}: {key} must be text")
        if item.get("kind", "") not in ("", *FURNITURE_KINDS):
            raise InputDataError(f"{path}: {where}: kind {item['kind']!r} is not a furniture kind "
                                 f"(known: {', '.join(FURNITURE_KINDS)})")
        levels = item.get("levels", [])
        if not isinstance(levels, list):
            raise InputDataError(f"{path}: {where}: levels must be a list of heights")
        boxes.append(FurnitureBox(
            *(_span(path, where, k, item[k]) for k in "xyz"),
            kind=item.get("kind", ""), name=item.get("name", ""),
            levels=tuple(finite_number(path, where, "levels", v, MAX_COORDINATE_M) for v in levels)))
    return tuple(boxes)


def scene_from_dict(data: Any, path: Path | str = "scene") -> Scene:
    """Validate a parsed scene object (``path`` names it in error messages)."""
    path = Path(path)
    if not isinstance(data, dict) or not isinstance(data.get("tags"), list):
        raise InputDataError(f"{path}: a scene is an object with a list of tags")
    _refuse_near_misses(path, "", data, SCENE_KEYS)
    tags = _tags(path, data["tags"])
    bounds: dict[str, dict[str, Any] | None] = {}
    for section, keys in (("track", ("x", "y")), ("region", ("x", "y", "z"))):
        value = data.get(section)
        if value is None:
            bounds[section] = None
            continue
        if not isinstance(value, dict):
            raise InputDataError(f"{path}: {section} must be an object")
        _refuse_near_misses(path, f"{section}: ", value,
                            (*keys, "antenna_z") if section == "track" else keys)
        for key in keys:
            if key in value:
                _span(path, section, key, value[key])
        if "antenna_z" in value:
            finite_number(path, section, "antenna_z", value["antenna_z"], MAX_COORDINATE_M)
        bounds[section] = dict(value)
    furniture = _furniture(path, data.get("furniture", []))
    extra = {k: v for k, v in data.items() if k not in ("tags", "track", "region", "furniture")}
    return Scene(tags, bounds["track"], bounds["region"], extra, furniture, source=str(path))


def furniture_to_dict(box: FurnitureBox) -> dict[str, Any]:
    """A box as the JSON object of the ``furniture`` list."""
    out: dict[str, Any] = {"kind": box.kind, "name": box.name, "x": list(box.x), "y": list(box.y),
                           "z": list(box.z)}
    if box.levels:
        out["levels"] = list(box.levels)
    return out


def scene_to_dict(scene: Scene) -> dict[str, Any]:
    """A scene as the JSON object of ``scene.json``."""
    out: dict[str, Any] = {}
    if scene.track is not None:
        out["track"] = scene.track
    if scene.region is not None:
        out["region"] = scene.region
    out["tags"] = [
        {"epc": t.epc, "x": t.x, "y": t.y, "z": t.z, "los": t.los} for t in scene.tags
    ]
    if scene.furniture:
        out["furniture"] = [furniture_to_dict(b) for b in scene.furniture]
    out.update(scene.extra)
    return out


def write_scene(scene: Scene, path: str | Path) -> None:
    """Write ``scene.json``, atomically."""
    write_json(scene_to_dict(scene), path)
