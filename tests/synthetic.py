"""Hand-made logs from the phase model of SPEC.md, independent of the simulator."""

from __future__ import annotations

import math

import numpy as np

from rlsar.config import SPEED_OF_LIGHT
from rlsar.records import Feedback, Reads, ScanLog

T0 = 1_700_000_000.0  # [s] an arbitrary Unix epoch start
TAU_INIT = [(0.5, 0.5), (0.5, 1.5), (2.5, 1.5), (2.5, 0.5), (0.5, 0.5)]


def path_log(
    tags: dict[str, tuple[float, float, float]],
    waypoints=TAU_INIT,
    *,
    speed_mm_min: float = 1000.0,
    rate_hz: float = 10.0,
    antenna_z: float = 2.4,
    frequency_hz: float | np.ndarray = 915e6,
    distance_noise_m: float = 0.0,
    period: float = math.pi,
    offsets: dict[str, float] | None = None,
    rng: np.random.Generator | None = None,
    feedback_hz: float = 10.0,
) -> ScanLog:
    """Reads of each tag at ``rate_hz`` along straight segments at constant speed."""
    rng = rng or np.random.default_rng(0)
    wp = np.asarray(waypoints, dtype=float)
    seg = np.hypot(*np.diff(wp, axis=0).T)
    speed = speed_mm_min / 60_000.0
    cum = np.concatenate([[0.0], np.cumsum(seg)]) / speed
    duration = cum[-1]
    ft = np.arange(0.0, duration + 1e-9, 1.0 / feedback_hz)
    if ft[-1] < duration:
        ft = np.append(ft, duration)
    fx, fy = np.interp(ft, cum, wp[:, 0]), np.interp(ft, cum, wp[:, 1])
    cols = {k: [] for k in ("t", "epc", "rssi", "phase", "freq")}
    for k, (epc, (x, y, z)) in enumerate(tags.items()):
        n = int(duration * rate_hz)
        t = np.sort(rng.uniform(0.0, duration, n))
        ax, ay = np.interp(t, cum, wp[:, 0]), np.interp(t, cum, wp[:, 1])
        r = np.sqrt((ax - x) ** 2 + (ay - y) ** 2 + (antenna_z - z) ** 2)
        r = r + rng.uniform(-distance_noise_m, distance_noise_m, n)
        f = np.broadcast_to(np.asarray(frequency_hz, dtype=float), (n,)) if np.ndim(
            frequency_hz) == 0 else np.asarray(frequency_hz)[rng.integers(0, len(frequency_hz), n)]
        theta = (offsets or {}).get(epc, 0.7 * k)
        phase = np.mod(4 * math.pi * r * f / SPEED_OF_LIGHT + theta, period)
        cols["t"].append(t + T0)
        cols["epc"].append(np.full(n, epc))
        cols["rssi"].append(-50.0 - 10 * r)
        cols["phase"].append(phase)
        cols["freq"].append(np.asarray(f, dtype=float))
    order = np.argsort(np.concatenate(cols["t"]), kind="stable")
    reads = Reads.from_columns(*(np.concatenate(cols[c])[order]
                                 for c in ("t", "epc", "rssi", "phase", "freq")))
    return ScanLog(Feedback.from_columns(ft + T0, fx, fy), reads)
