"""The planner's state vector of thesis eq. 3.14, built by one function for training and run time.

For the N tags nearest the antenna that have not converged (padded with
converged dummies when fewer remain): (x_est, y_est, c_x, c_y, L_f), then
(s_total, a_x, a_y) and, beyond the thesis (version 2), three numbers that
let one policy serve any tag count and step budget: the share of targets
still open, the share never located, and the share of the step budget
left. Every entry lies in [−1, 1]:

- positions x, y (estimates and antenna) map the track bounds onto [−1, 1];
- c_x, c_y are divided by the region's extent and capped at 1 (∞ → 1);
- L_f is 1 for a localized tag (only padding, since converged tags are
  not selected), 0 otherwise;
- s_total is divided by ``DISTANCE_SCALE_M`` (180 m, the scale α = 1/180 of
  eq. 3.15 implies) and capped at 1;
- the shares lie in [0, 1] (steps left: 1 right after τ_init, 0 at the limit).

A tag never located yet sits at the track's centre with c_x = c_y = 1, and
ranks after every located tag.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from rlsar.config import Settings
from rlsar.planning.base import PlannerState
from rlsar.sar.localizer import TagEstimate

N_TAGS = 5  # N of thesis footnote 5
FEATURES_PER_TAG = 5
DISTANCE_SCALE_M = 180.0  # [m]
GLOBAL_FEATURES = 6  # s_total, a_x, a_y, open share, never-located share, steps left
OBSERVATION_VERSION = 2  # bump when the layout changes; saved with every trained policy


def observation_size(n_tags: int = N_TAGS) -> int:
    """Length of the state vector, 5N + 6."""
    return FEATURES_PER_TAG * n_tags + GLOBAL_FEATURES


OBSERVATION_SIZES = {  # entries of each layout version; later versions append to earlier ones
    1: lambda n: FEATURES_PER_TAG * n + 3,
    2: observation_size,
}


def _unit(value: float, lo: float, hi: float) -> float:
    return float(np.clip(2.0 * (value - lo) / (hi - lo) - 1.0, -1.0, 1.0))


def build_observation(state: PlannerState, n_tags: int = N_TAGS) -> np.ndarray:
    """The eq. 3.14 state of what the planner sees (layout version 2), float32, shape (5N + 6,)."""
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
    out[-6] = min(distance_m / DISTANCE_SCALE_M, 1.0)
    out[-5] = _unit(ax, x0, x1)
    out[-4] = _unit(ay, y0, y1)
    out[-3] = len(open_tags) / total
    out[-2] = unseen / total
    out[-1] = float(np.clip((budget - state.step) / budget, 0.0, 1.0))
    return out


def action_to_setpoint(action: np.ndarray, settings: Settings) -> tuple[float, float]:
    """The action (n_x, n_y) in [−1, 1]² mapped onto the track bounds [m]."""
    (x0, x1), (y0, y1) = settings.track.x, settings.track.y
    nx, ny = (float(np.clip(a, -1.0, 1.0)) for a in np.asarray(action, dtype=np.float64)[:2])
    return (x0 + (nx + 1.0) / 2.0 * (x1 - x0), y0 + (ny + 1.0) / 2.0 * (y1 - y0))
