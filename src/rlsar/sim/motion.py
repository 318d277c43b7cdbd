"""Timed antenna motion of a trajectory (thesis eq. 3.1) and its position feedback (eq. 3.2).

The simulated track moves in straight segments at each move's speed and
stops at every setpoint, like grbl executing ``G1`` lines one after another
(acceleration is neglected: at 1000 mm/min the ramp lasts a few milliseconds).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from rlsar.config import TrackConfig
from rlsar.errors import TrackError
from rlsar.records import Feedback, Move, path_length_m


@dataclass(frozen=True)
class Motion:
    """A piecewise-linear antenna path in time.

    Attributes:
        t: knot times [s], shape (k + 1,), non-decreasing; knot 0 is the start.
        xy: antenna position at each knot [m], shape (k + 1, 2).
        read: whether the reader is on during segment i (knot i to i + 1), shape (k,).
    """

    t: np.ndarray
    xy: np.ndarray
    read: np.ndarray

    @property
    def length_m(self) -> float:
        """Distance travelled along the path [m]."""
        return path_length_m(self.xy) if len(self.read) else 0.0

    @property
    def end_time(self) -> float:
        """Time the last setpoint is reached [s]."""
        return float(self.t[-1])

    def position(self, t: np.ndarray) -> np.ndarray:
        """Antenna (x, y) at times ``t`` [m], shape (n, 2)."""
        return np.column_stack([np.interp(t, self.t, self.xy[:, 0]),
                                np.interp(t, self.t, self.xy[:, 1])])


def plan_motion(
    start_xy: tuple[float, float], moves: Sequence[Move], track: TrackConfig, t0: float
) -> Motion:
    """Knot times and positions of a trajectory flown from ``start_xy`` at time ``t0``.

    Raises:
        TrackError: a setpoint lies outside the track bounds (checked before anything moves).
    """
    for i, m in enumerate(moves):
        track.require(m.x, m.y, f"move {i + 1}")
        if not m.speed_mm_min > 0:
            raise TrackError(f"move {i + 1}: speed {m.speed_mm_min} mm/min is not positive")
    xy = np.array([start_xy, *[(m.x, m.y) for m in moves]], dtype=np.float64)
    seg = np.hypot(*np.diff(xy, axis=0).T) if moves else np.zeros(0)
    speed = np.array([m.speed_mm_min for m in moves], dtype=np.float64) / 60_000.0  # [m/s]
    t = t0 + np.concatenate([[0.0], np.cumsum(seg / speed)]) if moves else np.array([t0])
    return Motion(t, xy, np.array([m.read for m in moves], dtype=bool))


def sample_feedback(
    motion: Motion, rate_hz: float, jitter_s: float, rng: np.random.Generator
) -> Feedback:
    """Position reports at ``rate_hz`` with Gaussian timing jitter, plus the end points.

    The first and last reports are at the start and end of the motion (grbl
    reports Idle there), so every read of the scan lies inside the span.
    """
    t0, t1 = float(motion.t[0]), motion.end_time
    period = 1.0 / rate_hz
    ticks = t0 + period * np.arange(1, max(0, int(np.floor((t1 - t0) / period))) + 1)
    if jitter_s > 0 and ticks.size:
        ticks = ticks + np.clip(rng.normal(0.0, jitter_s, ticks.size), -period / 4, period / 4)
    ticks = ticks[(ticks > t0) & (ticks < t1)]
    t = np.concatenate([[t0], ticks, [t1]]) if t1 > t0 else np.array([t0, t0 + 1e-3])
    xy = motion.position(t)
    return Feedback(t, xy[:, 0], xy[:, 1])


def sample_read_times(
    motion: Motion, rate_hz: float, rng: np.random.Generator
) -> np.ndarray:
    """Poisson read times at ``rate_hz`` over the segments whose read flag is set (sorted)."""
    starts, ends = motion.t[:-1][motion.read], motion.t[1:][motion.read]
    durations = ends - starts
    total = float(durations.sum())
    if total <= 0:
        return np.zeros(0)
    n = rng.poisson(rate_hz * total)
    u = np.sort(rng.uniform(0.0, total, n))
    cum = np.concatenate([[0.0], np.cumsum(durations)])
    seg = np.clip(np.searchsorted(cum, u, side="right") - 1, 0, len(durations) - 1)
    return starts[seg] + (u - cum[seg])
