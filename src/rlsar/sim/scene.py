"""Scenes: the thesis store (§4.3, Table 4.1), a seeded random generator, and their geometry.

Furniture is the scene's list of :class:`~rlsar.records.FurnitureBox`:
axis-aligned boxes with a ``kind`` (shelf, rack, sofa) and, for shelves, the
heights of their boards. Line-of-sight tags sit on top
surfaces, rack bars, sofas and the floor; hidden (NLoS) tags sit in shelf
compartments under a board.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import numpy as np

from rlsar.config import Settings
from rlsar.errors import ConfigError, InputDataError
from rlsar.records import FurnitureBox, Scene, SceneTag, read_scene
from rlsar.sim.radio import Surface

EPC_PREFIX = "E28068940000"  # 12 hex digits; a running number makes the other 12


# Random scenes (sizes [m]): (kind, x extent, y extent, height), placed without overlap.
RANDOM_FURNITURE = (("shelf", 1.0, 0.4, 1.5), ("shelf", 0.4, 1.0, 1.2), ("rack", 1.2, 0.1, 1.5),
                    ("sofa", 0.8, 0.5, 0.85))
PLACEMENT_TRIES = 200  # random placements tried per box before the last one is kept
FURNITURE_GAP_M = 0.15  # [m] least gap between two random boxes
WALL_GAP_M = 0.05  # [m] least gap between a random box and the track's edge
FLOOR_MARGIN_M = 0.1  # [m] floor tags keep this far from the track's edge
TAG_MARGIN_X_M = 0.05  # [m] a tag on a box keeps this far from its x edges
TAG_MARGIN_Y_M = 0.02  # [m] and this far from its y edges
RACK_LOWEST_M = 0.8  # [m] lowest tag on a rack's bar
RACK_TOP_CLEARANCE_M = 0.05  # [m] highest tag on a rack: this far below its top


def epc_for(index: int) -> str:
    """A 96-bit EPC (24 hex digits) for tag number ``index``."""
    return f"{EPC_PREFIX}{index:012X}"


STORE_FURNITURE = (
    FurnitureBox((0.3, 1.3), (1.55, 1.95), (0.0, 1.5), "shelf", "shelf-a", (0.0, 0.5, 1.0, 1.5)),
    FurnitureBox((2.45, 2.85), (0.3, 1.3), (0.0, 1.2), "shelf", "shelf-b", (0.0, 0.6, 1.2)),
    FurnitureBox((0.6, 1.8), (0.35, 0.45), (0.0, 1.5), "rack", "rack"),
    FurnitureBox((1.5, 2.3), (1.0, 1.5), (0.0, 0.85), "sofa", "sofa"),
)

# (x, y, z, los, item) — 11 line-of-sight and 4 hidden tags; 5 clothes, 10 other items.
_STORE_TAGS = [
    (0.5, 1.75, 1.5, True, "shoebox"), (1.1, 1.70, 1.5, True, "box"),
    (2.65, 0.5, 1.2, True, "shoes"), (2.6, 1.1, 1.2, True, "box"),
    (0.8, 0.4, 1.2, True, "shirt"), (1.3, 0.4, 1.1, True, "jacket"), (1.7, 0.4, 1.3, True, "dress"),
    (1.7, 1.2, 0.45, True, "sweater"), (2.1, 1.25, 0.5, True, "jeans"),
    (0.4, 0.9, 0.0, True, "shoes"), (2.0, 0.7, 0.0, True, "shoes"),
    (0.7, 1.75, 0.5, False, "box"), (1.0, 1.8, 1.0, False, "shoebox"),
    (2.65, 0.8, 0.0, False, "shoes"), (2.7, 0.5, 0.6, False, "box"),
]


def store_scene() -> Scene:
    """The thesis store scene: 15 tags on shelves, a rack, a sofa and the floor of 3 × 2 m."""
    tags = tuple(SceneTag(epc_for(i + 1), x, y, z, los) for i, (x, y, z, los, _) in
                 enumerate(_STORE_TAGS))
    items = {epc_for(i + 1): item for i, (*_, item) in enumerate(_STORE_TAGS)}
    return Scene(
        tags,
        track={"x": [0.0, 3.0], "y": [0.0, 2.0], "antenna_z": 2.4},
        region={"x": [0.0, 3.0], "y": [0.0, 2.0], "z": [0.0, 1.6]},
        extra={"name": "thesis-store", "items": items},
        furniture=STORE_FURNITURE,
    )


def random_scene(
    n_tags: int,
    *,
    rng: np.random.Generator,
    hidden_share: float = 4 / 15,
    track_x: float = 3.0,
    track_y: float = 2.0,
    height: float = 1.6,
    antenna_z: float = 2.4,
) -> Scene:
    """A seeded random store: two shelves, a rack and a sofa, tags on and in them.

    Args:
        n_tags: number of tags.
        rng: the random generator (the only source of randomness).
        hidden_share: fraction of tags hidden in shelf compartments (NLoS).
        track_x: track length along x [m] (the region matches the track).
        track_y: track length along y [m].
        height: top of the localization region [m].
        antenna_z: antenna height [m].
    """
    if n_tags < 1:
        raise InputDataError(f"random scene: n_tags must be at least 1, got {n_tags}")
    if not 0 <= hidden_share <= 1:
        raise InputDataError(f"random scene: hidden_share must be in [0, 1], got {hidden_share}")
    furniture = _random_furniture(rng, track_x, track_y, height)
    shelves = [f for f in furniture if f.kind == "shelf"]
    n_hidden = int(round(hidden_share * n_tags))
    tags: list[SceneTag] = []
    for i in range(n_tags):
        if i < n_hidden:
            shelf = shelves[rng.integers(len(shelves))]
            levels = shelf.levels[:-1]  # below the top board: inside a compartment
            z = float(levels[rng.integers(len(levels))])
            box, los = shelf, False
        else:
            choice = rng.integers(len(furniture) + 1)
            if choice == len(furniture):  # on the floor, in the open
                x = rng.uniform(FLOOR_MARGIN_M, track_x - FLOOR_MARGIN_M)
                y = rng.uniform(FLOOR_MARGIN_M, track_y - FLOOR_MARGIN_M)
                tags.append(SceneTag(epc_for(i + 1), round(x, 3), round(y, 3), 0.0, True))
                continue
            box = furniture[choice]
            z = box.top_m()
            los = True
            if box.kind == "rack":  # anywhere on the hanging bar's height
                z = float(rng.uniform(RACK_LOWEST_M, box.z[1] - RACK_TOP_CLEARANCE_M))
        x = rng.uniform(box.x[0] + TAG_MARGIN_X_M, box.x[1] - TAG_MARGIN_X_M)
        y = rng.uniform(box.y[0] + TAG_MARGIN_Y_M, box.y[1] - TAG_MARGIN_Y_M)
        tags.append(SceneTag(epc_for(i + 1), round(float(x), 3), round(float(y), 3),
                             round(z, 3), los))
    order = rng.permutation(n_tags)  # hidden tags are not always the first EPCs
    tags = [dataclasses.replace(tags[j], epc=epc_for(k + 1)) for k, j in enumerate(order)]
    return Scene(
        tuple(tags),
        track={"x": [0.0, track_x], "y": [0.0, track_y], "antenna_z": antenna_z},
        region={"x": [0.0, track_x], "y": [0.0, track_y], "z": [0.0, height]},
        extra={"name": "random"},
        furniture=furniture,
    )


EVALUATION_STREAM = 0x5CE4E  # seeds evaluation scenes apart from every training draw


def evaluation_scenes(count: int, seed: int, n_tags: int = 15, *, track_x: float = 3.0,
                      track_y: float = 2.0) -> list[Scene]:
    """``count`` random scenes for evaluation: scene i is drawn from its own seed (seed + i).

    They come from a random stream of their own, so a policy trained on
    generator draws (``ScanEnv``) has not seen them. ``track_x`` × ``track_y``
    [m] is each scene's track (the thesis' 3 × 2 m by default).
    """
    scenes = []
    for i in range(count):
        scene = random_scene(n_tags, rng=np.random.default_rng([EVALUATION_STREAM, seed + i]),
                             track_x=track_x, track_y=track_y)
        scenes.append(dataclasses.replace(scene, extra={**scene.extra, "name": f"random-{seed + i}"}))
    return scenes


def _random_furniture(rng: np.random.Generator, track_x: float, track_y: float,
                      height: float) -> tuple[FurnitureBox, ...]:
    """Four non-overlapping boxes inside the track area (sizes of ``RANDOM_FURNITURE``)."""
    specs = [(kind, wx, wy, min(hz, height)) for kind, wx, wy, hz in RANDOM_FURNITURE]
    placed: list[dict[str, Any]] = []
    for kind, wx, wy, hz in specs:
        wx, wy = min(wx, 0.45 * track_x), min(wy, 0.45 * track_y)
        for _ in range(PLACEMENT_TRIES):
            x0 = rng.uniform(WALL_GAP_M, track_x - wx - WALL_GAP_M)
            y0 = rng.uniform(WALL_GAP_M, track_y - wy - WALL_GAP_M)
            box = {"kind": kind, "x": [round(x0, 3), round(x0 + wx, 3)],
                   "y": [round(y0, 3), round(y0 + wy, 3)], "z": [0.0, round(hz, 3)]}
            if all(not _overlap(box, other, FURNITURE_GAP_M) for other in placed):
                break
        if kind == "shelf":
            n_levels = 3 if hz >= 1.0 else 2
            box["levels"] = [round(hz * k / n_levels, 3) for k in range(n_levels + 1)]
        box["name"] = f"{kind}-{len(placed) + 1}"
        placed.append(box)
    return tuple(FurnitureBox(tuple(b["x"]), tuple(b["y"]), tuple(b["z"]), b["kind"], b["name"],
                              tuple(b.get("levels", ()))) for b in placed)


def _overlap(a, b, margin):
    return not (a["x"][1] + margin <= b["x"][0] or b["x"][1] + margin <= a["x"][0]
                or a["y"][1] + margin <= b["y"][0] or b["y"][1] + margin <= a["y"][0])


def furniture_surfaces(scene: Scene) -> tuple[Surface, ...]:
    """Vertical sides of shelves and sofas, as reflectors for the multipath model."""
    out: list[Surface] = []
    for box in scene.furniture:
        if box.kind not in ("shelf", "sofa"):
            continue
        (x0, x1), (y0, y1), (z0, z1) = box.x, box.y, box.z
        out += [Surface(0, x0, (y0, y1), (z0, z1)), Surface(0, x1, (y0, y1), (z0, z1)),
                Surface(1, y0, (x0, x1), (z0, z1)), Surface(1, y1, (x0, x1), (z0, z1))]
    return tuple(out)


def settings_for_scene(settings: Settings, scene: Scene) -> Settings:
    """Settings whose track and region are the scene's where the scene gives them."""
    track = settings.track
    if scene.track:  # the scene's bounds and height; the rest (speed, frame, watchdog) as configured
        track = dataclasses.replace(
            track,
            x=tuple(scene.track.get("x", track.x)),  # type: ignore[arg-type]
            y=tuple(scene.track.get("y", track.y)),  # type: ignore[arg-type]
            antenna_z=float(scene.track.get("antenna_z", track.antenna_z)),
        )
    region = settings.region
    if scene.region:
        region = dataclasses.replace(region, **{k: tuple(scene.region[k])
                                                for k in ("x", "y", "z") if k in scene.region})
    out = dataclasses.replace(settings, track=track, region=region)
    try:
        out.check()
    except ConfigError as exc:  # the scene's bounds made the configuration unusable: say so
        raise InputDataError(f"{scene.source}: with this scene's track and region, {exc}") from None
    return out


def settings_on_a_real_track(settings: Settings, scene: Scene) -> Settings:
    """Settings for a real track with a scene behind the simulated reader (``--reader sim``).

    The scene gives the region; the track is the real one, so its bounds are
    the tighter of the configuration's and the scene's, and the antenna height
    is the configuration's. A scene whose track does not overlap the
    configured one is refused.
    """
    merged = settings_for_scene(settings, scene)
    real, wanted = settings.track, merged.track
    x = (max(real.x[0], wanted.x[0]), min(real.x[1], wanted.x[1]))
    y = (max(real.y[0], wanted.y[0]), min(real.y[1], wanted.y[1]))
    if not (x[1] > x[0] and y[1] > y[0]):
        raise InputDataError(
            f"scene track x {list(wanted.x)}, y {list(wanted.y)} does not overlap the configured "
            f"track x {list(real.x)}, y {list(real.y)}")
    out = dataclasses.replace(merged, track=dataclasses.replace(real, x=x, y=y))
    out.check()
    return out


def check_scene_in_region(scene: Scene, settings: Settings, source: str = "scene") -> None:
    """Refuse a scene with a tag outside the localization region or above the antenna."""
    r = settings.region
    for i, t in enumerate(scene.tags):
        inside = (r.x[0] <= t.x <= r.x[1] and r.y[0] <= t.y <= r.y[1] and r.z[0] <= t.z <= r.z[1])
        if not inside:
            raise InputDataError(
                f"{source}: tag {i + 1} ({t.epc}) at ({t.x}, {t.y}, {t.z}) is outside the region "
                f"x {list(r.x)}, y {list(r.y)}, z {list(r.z)}"
            )
        if t.z >= settings.track.antenna_z:
            raise InputDataError(f"{source}: tag {i + 1} ({t.epc}) is not below the antenna plane")


BUILTIN_SCENES = {"store": store_scene}


def load_scene(name_or_path: str | Path) -> Scene:
    """A scene file, or a built-in scene by name (``store``: the thesis store)."""
    factory = BUILTIN_SCENES.get(str(name_or_path))
    if factory is not None:
        return factory()
    path = Path(name_or_path)
    if not path.exists():
        raise InputDataError(
            f"{path}: scene file not found (built-in scenes: {', '.join(BUILTIN_SCENES)})")
    return read_scene(path)
