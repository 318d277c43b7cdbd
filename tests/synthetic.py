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
    hop_dwell_s: float | None = None,
    channel_offsets: np.ndarray | None = None,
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
        theta = np.full(n, (offsets or {}).get(epc, 0.7 * k))
        if np.ndim(frequency_hz) == 0:
            f = np.full(n, float(frequency_hz))
        else:
            table = np.asarray(frequency_hz, dtype=float)
            if hop_dwell_s is None:
                ch = rng.integers(0, len(table), n)
            else:  # the reader visits channels in a fixed pseudo-random order
                order = np.random.default_rng(99).permutation(len(table))
                ch = order[(t // hop_dwell_s).astype(int) % len(table)]
            f = table[ch]
            if channel_offsets is not None:
                theta = theta + channel_offsets[ch]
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


FCC_CHANNELS_HZ = 902.75e6 + 0.5e6 * np.arange(50)


def stop_and_go_log(
    tags: dict[str, tuple[float, float, float]],
    waypoints=TAU_INIT,
    *,
    step_m: float = 0.02,
    reads_per_stop: int = 200,
    dwell_s: float = 2.0,
    channels_hz: np.ndarray = FCC_CHANNELS_HZ[:4],
    channel_offsets: np.ndarray | None = None,
    distance_noise_m: float = 0.0,
    period: float = math.pi,
    antenna_z: float = 2.4,
    rng: np.random.Generator | None = None,
) -> ScanLog:
    """The antenna steps ``step_m`` along the path, pausing for many reads at each stop."""
    rng = rng or np.random.default_rng(0)
    wp = np.asarray(waypoints, dtype=float)
    seg = np.hypot(*np.diff(wp, axis=0).T)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    s = np.arange(0.0, cum[-1] + 1e-9, step_m)
    sx, sy = np.interp(s, cum, wp[:, 0]), np.interp(s, cum, wp[:, 1])
    offs = np.zeros(len(channels_hz)) if channel_offsets is None else channel_offsets
    ft, fx, fy, cols = [], [], [], {k: [] for k in ("t", "epc", "rssi", "phase", "freq")}
    for i, (x0, y0) in enumerate(zip(sx, sy, strict=True)):
        start = i * (dwell_s + 1.0)
        ft += [start, start + dwell_s]
        fx += [x0, x0]
        fy += [y0, y0]
        for k, (epc, (x, y, z)) in enumerate(tags.items()):
            t = np.sort(rng.uniform(start, start + dwell_s, reads_per_stop))
            ch = rng.integers(0, len(channels_hz), reads_per_stop)
            r = math.sqrt((x0 - x) ** 2 + (y0 - y) ** 2 + (antenna_z - z) ** 2)
            r = r + rng.uniform(-distance_noise_m, distance_noise_m, reads_per_stop)
            f = channels_hz[ch]
            cols["t"].append(t + T0)
            cols["epc"].append(np.full(reads_per_stop, epc))
            cols["rssi"].append(np.full(reads_per_stop, -55.0))
            cols["phase"].append(np.mod(4 * math.pi * r * f / SPEED_OF_LIGHT + 0.7 * k + offs[ch],
                                        period))
            cols["freq"].append(f)
    order = np.argsort(np.concatenate(cols["t"]), kind="stable")
    reads = Reads.from_columns(*(np.concatenate(cols[c])[order]
                                 for c in ("t", "epc", "rssi", "phase", "freq")))
    return ScanLog(Feedback.from_columns(np.array(ft) + T0, fx, fy), reads)
