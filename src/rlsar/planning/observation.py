"""The planner's state vector of thesis eq. 3.14, built by one function for training and run time.

For the N tags nearest the antenna that have not converged (padded with
converged dummies when fewer remain): (x_est, y_est, c_x, c_y, L_f), then
(s_total, a_x, a_y) and, beyond the thesis (version 2), three numbers that
let one policy serve any tag count and step budget: the share of targets
still open, the share never located, and the share of the step budget
left. Version 3 appends, for the same N tags in the same order, how far
each is from eq. 3.13's bounds on the box that decides convergence
(``[convergence] box``: the region or the interval) and on the DoP:
(q_x, q_y, q_z, q_dop), q = log2(size / bound) / 3 capped to [−1, 1], so
0 is the bound, −1 an eighth of it and 1 eight times it. The thesis' c_x,
c_y say nothing of the height, which is what keeps most open tags open in
the realistic preset (docs/history.md). Version 4 appends two maps of the
whole track, ``MAP_CELLS`` cells each (x-major), so that the policy sees
every open tag however many there are, and the ground already flown: the
open located tags in each cell (``TAGS_PER_FULL_CELL`` of them give 1) and
the metres flown through it, τ_init included (its width plus its height
give 1). Every entry lies in [−1, 1]:

- positions x, y (estimates and antenna) map the track bounds onto [−1, 1];
- c_x, c_y are divided by the region's extent and capped at 1 (∞ → 1);
- L_f is 1 for a localized tag (only padding, since converged tags are
  not selected), 0 otherwise;
- s_total is divided by ``DISTANCE_SCALE_M`` (180 m, the scale α = 1/180 of
  eq. 3.15 implies) and capped at 1;
- the shares lie in [0, 1] (steps left: 1 right after τ_init, 0 at the limit);
- q is 1 for a tag never located and −1 for padding.

A tag never located yet sits at the track's centre with c_x = c_y = 1, and
ranks after every located tag.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from rlsar.config import ConvergenceConfig, Settings
from rlsar.planner import PlannerState
from rlsar.sar.localizer import TagEstimate

N_TAGS = 5  # N of thesis footnote 5
FEATURES_PER_TAG = 5
DISTANCE_SCALE_M = 180.0  # [m]
GLOBAL_FEATURES = 6  # s_total, a_x, a_y, open share, never-located share, steps left
BOUND_FEATURES_PER_TAG = 4  # version 3: q_x, q_y, q_z, q_dop
BOUND_OCTAVES = 3.0  # q = ±1 at 2**±3 times the bound
MAP_CELLS = (8, 4)  # version 4: cells of the open-tag and flown maps along x and y
TAGS_PER_FULL_CELL = 2.0  # open located tags that fill a cell of the open-tag map
OBSERVATION_VERSION = 4  # bump when the layout changes; saved with every trained policy


def _size_v3(n_tags: int) -> int:
    return (FEATURES_PER_TAG + BOUND_FEATURES_PER_TAG) * n_tags + GLOBAL_FEATURES


def observation_size(n_tags: int = N_TAGS) -> int:
    """Length of the state vector, 5N + 6 + 4N + 2·cells."""
    return _size_v3(n_tags) + 2 * MAP_CELLS[0] * MAP_CELLS[1]


OBSERVATION_SIZES = {  # entries of each layout version; later versions append to earlier ones
    1: lambda n: FEATURES_PER_TAG * n + 3,
    2: lambda n: FEATURES_PER_TAG * n + GLOBAL_FEATURES,
    3: _size_v3,
    4: observation_size,
}


def _unit(value: float, lo: float, hi: float) -> float:
    return float(np.clip(2.0 * (value - lo) / (hi - lo) - 1.0, -1.0, 1.0))


def _to_bound(size: float, bound: float) -> float:
    """The version-3 entry log2(size / bound) / 3 in [−1, 1]; an infinite size gives 1."""
    if not math.isfinite(size):
        return 1.0
    if size <= 0.0:
        return -1.0
    return float(np.clip(math.log2(size / bound) / BOUND_OCTAVES, -1.0, 1.0))


def bound_excess(estimate: TagEstimate, criteria: ConvergenceConfig) -> tuple[float, ...]:
    """(q_x, q_y, q_z, q_dop) of version 3: each size against its eq. 3.13 bound, in [−1, 1].

    The sizes are the box ``criteria.box`` names and the DoP; a tag never
    located gives 1 for each (its sizes are unknown, so as far as can be).
    """
    if estimate.position is None:
        return (1.0,) * BOUND_FEATURES_PER_TAG
    sizes = (*estimate.box(criteria.box), estimate.dop)
    bounds = (criteria.cx, criteria.cy, criteria.cz, criteria.dop)
    return tuple(_to_bound(v, b) for v, b in zip(sizes, bounds, strict=True))


def scene_maps(state: PlannerState) -> tuple[np.ndarray, np.ndarray]:
    """Version 4's maps over the track, each of shape ``MAP_CELLS``: open located tags, ground flown."""
    (x0, x1), (y0, y1) = state.settings.track.x, state.settings.track.y
    nx, ny = MAP_CELLS
    edges = (np.linspace(x0, x1, nx + 1), np.linspace(y0, y1, ny + 1))
    located = np.array([e.position[:2] for e in state.estimates
                        if not e.converged and e.position is not None]).reshape(-1, 2)
    tags, _, _ = np.histogram2d(np.clip(located[:, 0], x0, x1), np.clip(located[:, 1], y0, y1),
                                bins=edges)
    flown = np.zeros(MAP_CELLS)
    path = np.asarray(state.path, dtype=float).reshape(-1, 2)
    for a, b in zip(path[:-1], path[1:], strict=True):  # each segment cut where it crosses a cell edge
        step = b - a
        cuts = [0.0, 1.0]
        for axis in (0, 1):
            if abs(step[axis]) > 1e-12:
                t = (edges[axis][1:-1] - a[axis]) / step[axis]
                cuts.extend(t[(t > 0.0) & (t < 1.0)])
        cuts = np.unique(cuts)
        mid = a + ((cuts[:-1] + cuts[1:]) / 2)[:, None] * step
        length = np.diff(cuts) * float(np.hypot(*step))
        for ix, iy, share in _cells_of(mid, edges):
            np.add.at(flown, (ix, iy), share * length)
    cell = (x1 - x0) / nx + (y1 - y0) / ny
    return (np.minimum(tags / TAGS_PER_FULL_CELL, 1.0), np.minimum(flown / cell, 1.0))


def _cells_of(points: np.ndarray, edges: tuple[np.ndarray, np.ndarray]):
    """(ix, iy, share) per point; a point on an inner cell edge is shared half and half across it."""
    sides = []
    for axis in (0, 1):
        e, v = edges[axis], points[:, axis]
        upper = np.clip(np.searchsorted(e, v, side="right") - 1, 0, len(e) - 2)
        on_edge = np.isclose(v, e[upper]) & (upper > 0)
        sides.append(((upper, np.where(on_edge, 0.5, 1.0)),
                      (np.maximum(upper - 1, 0), np.where(on_edge, 0.5, 0.0))))
    for ix, wx in sides[0]:
        for iy, wy in sides[1]:
            yield ix, iy, wx * wy


def build_observation(state: PlannerState, n_tags: int = N_TAGS) -> np.ndarray:
    """The eq. 3.14 state of what the planner sees (layout version 4), float32, shape (9N + 6 + 64,)."""
    estimates: Sequence[TagEstimate] = state.estimates
    settings, distance_m = state.settings, state.distance_m
    (x0, x1), (y0, y1) = settings.track.x, settings.track.y
    rx = max(settings.region.x[1] - settings.region.x[0], 1e-9)
    ry = max(settings.region.y[1] - settings.region.y[0], 1e-9)
    ax, ay = state.antenna
    open_tags = [e for e in estimates if not e.converged]

    def distance(e: TagEstimate) -> float:
        if e.position is None:
            return math.inf
        return math.hypot(e.position[0] - ax, e.position[1] - ay)

    chosen = sorted(open_tags, key=lambda e: (distance(e), e.epc))[:n_tags]
    out = np.zeros(observation_size(n_tags), dtype=np.float32)
    base = FEATURES_PER_TAG * n_tags + GLOBAL_FEATURES
    for i in range(n_tags):
        q = out[base + BOUND_FEATURES_PER_TAG * i: base + BOUND_FEATURES_PER_TAG * (i + 1)]
        q[:] = -1.0 if i >= len(chosen) else bound_excess(chosen[i], settings.convergence)
    for i in range(n_tags):
        row = out[FEATURES_PER_TAG * i: FEATURES_PER_TAG * (i + 1)]
        if i >= len(chosen):
            row[:] = (_unit(ax, x0, x1), _unit(ay, y0, y1), 0.0, 0.0, 1.0)
            continue
        e = chosen[i]
        if e.position is None:
            row[:] = (0.0, 0.0, 1.0, 1.0, 0.0)
            continue
        cx = min(e.interval[0] / rx, 1.0) if math.isfinite(e.interval[0]) else 1.0
        cy = min(e.interval[1] / ry, 1.0) if math.isfinite(e.interval[1]) else 1.0
        row[:] = (_unit(e.position[0], x0, x1), _unit(e.position[1], y0, y1), cx, cy, 0.0)
    total = max(len(estimates), 1)
    unseen = sum(1 for e in open_tags if e.position is None)
    budget = max(state.max_steps, 1)
    g = FEATURES_PER_TAG * n_tags
    out[g] = min(distance_m / DISTANCE_SCALE_M, 1.0)
    out[g + 1] = _unit(ax, x0, x1)
    out[g + 2] = _unit(ay, y0, y1)
    out[g + 3] = len(open_tags) / total
    out[g + 4] = unseen / total
    out[g + 5] = float(np.clip((budget - state.step) / budget, 0.0, 1.0))
    tags_map, flown_map = scene_maps(state)
    cells = tags_map.size
    start = _size_v3(n_tags)
    out[start:start + cells] = tags_map.ravel()
    out[start + cells:start + 2 * cells] = flown_map.ravel()
    return out


def mirrored(obs: np.ndarray, actions: np.ndarray, *, flip_x: bool, flip_y: bool,
             n_tags: int = N_TAGS) -> tuple[np.ndarray, np.ndarray]:
    """Layout-4 observations (M, size) and actions (M, 2) of the same states mirrored across the track.

    The track, the reader's pattern and the random scenes are symmetric about
    the track's centre lines, so a state mirrored in x (x → x0 + x1 − x) or y
    is as real a state, and the expert's setpoint mirrored is its choice there:
    imitation learns from four states per labelled one. Positions map the
    bounds onto [−1, 1] and so change sign; sizes, shares and the order of the
    nearest tags (by distance) stay; the maps turn over.
    """
    obs, actions = np.array(obs, dtype=np.float32), np.array(actions, dtype=np.float32)
    for axis, flip in enumerate((flip_x, flip_y)):
        if not flip:
            continue
        for i in range(n_tags):
            obs[:, FEATURES_PER_TAG * i + axis] *= -1.0
        obs[:, FEATURES_PER_TAG * n_tags + 1 + axis] *= -1.0
        actions[:, axis] *= -1.0
    cells = MAP_CELLS[0] * MAP_CELLS[1]
    start = _size_v3(n_tags)
    for m in range(2):
        block = obs[:, start + m * cells:start + (m + 1) * cells].reshape(-1, *MAP_CELLS)
        block = block[:, ::-1, :] if flip_x else block
        block = block[:, :, ::-1] if flip_y else block
        obs[:, start + m * cells:start + (m + 1) * cells] = block.reshape(-1, cells)
    return obs, actions


def action_to_setpoint(action: np.ndarray, settings: Settings) -> tuple[float, float]:
    """The action (n_x, n_y) in [−1, 1]² mapped onto the track bounds [m]."""
    (x0, x1), (y0, y1) = settings.track.x, settings.track.y
    nx, ny = (float(np.clip(a, -1.0, 1.0)) for a in np.asarray(action, dtype=np.float64)[:2])
    return (x0 + (nx + 1.0) / 2.0 * (x1 - x0), y0 + (ny + 1.0) / 2.0 * (y1 - y0))


def setpoint_to_action(setpoint: tuple[float, float], settings: Settings) -> np.ndarray:
    """The action (n_x, n_y) in [−1, 1]² whose setpoint (:func:`action_to_setpoint`) this is."""
    (x0, x1), (y0, y1) = settings.track.x, settings.track.y
    nx = 2.0 * (setpoint[0] - x0) / max(x1 - x0, 1e-12) - 1.0
    ny = 2.0 * (setpoint[1] - y0) / max(y1 - y0, 1e-12) - 1.0
    return np.clip(np.array([nx, ny], dtype=np.float32), -1.0, 1.0)
