"""What a configuration will allocate, estimated before anything is allocated (``[sar] max_memory_mb``).

A grid of 1 mm voxels, a refinement factor of 100,000, a read rate of 1e9/s
or a track speed of 0.01 mm/min each asks for gigabytes; the estimate names
the key that asks for the most, so the run is refused in one line instead of
ending in a MemoryError after minutes.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from rlsar.errors import ConfigError

if TYPE_CHECKING:
    from rlsar.config.sections import Settings

BUDGET_TAGS = 15  # tags the grid estimate provisions for (the thesis store's count)
POINT_BYTES = 24  # [B] one voxel centre, three float64
TAG_VOXEL_BYTES = 32  # [B] per voxel and tag: the global hologram and one open cluster's sums
READ_BYTES = 96  # [B] one simulated read with its temporaries (time, EPC, RSSI, phase, frequency)
FEEDBACK_BYTES = 48  # [B] one simulated position report with its temporaries
MIB = 2**20


def _count(n: float) -> str:
    """A count as a message gives it: digits grouped, or 1.2e+20 where digits would not help."""
    return f"{n:,.0f}" if n < 1e15 else f"{n:.2g}"


def _levels(lo: float, hi: float, step: float) -> float:
    return math.floor((hi - lo) / step + 1e-9) + 1


def memory_needs(settings: Settings) -> dict[str, float]:
    """Estimated peak bytes of each part, keyed by the configuration keys that size it."""
    g, r, sar, sim, track = (settings.grid, settings.region, settings.sar, settings.sim,
                             settings.track)
    voxels = _levels(*r.x, g.dx) * _levels(*r.y, g.dy) * _levels(*r.z, g.dz)
    needs = {f"grid.dx, dy, dz over the region: {_count(voxels)} voxels": voxels * (POINT_BYTES
                                                             + BUDGET_TAGS * TAG_VOXEL_BYTES)}
    if sar.refine:
        needs["sar.refine_factor"] = (2 * sar.refine_factor + 1) ** 3 * (POINT_BYTES + 16)
    width, depth = track.x[1] - track.x[0], track.y[1] - track.y[0]
    longest_scan_m = max(2 * (width + depth), math.hypot(width, depth))  # τ_init or a diagonal
    scan_s = longest_scan_m / (track.speed_mm_min / 60_000.0)
    scan = (f"track.speed_mm_min and sim.read_rate_hz: one simulated {longest_scan_m:.1f} m scan "
            f"at {track.speed_mm_min:g} mm/min lasts {_count(scan_s)} s at {sim.read_rate_hz:g} reads/s")
    needs[scan] = scan_s * (sim.read_rate_hz * READ_BYTES + sim.feedback_hz * FEEDBACK_BYTES)
    return needs


def check_memory(settings: Settings) -> None:
    """Refuse a configuration whose estimated memory exceeds ``[sar] max_memory_mb``.

    Raises:
        ConfigError: naming the key that asks for the most, the estimate and the budget.
    """
    needs = memory_needs(settings)
    budget = settings.sar.max_memory_mb * MIB
    key, worst = max(needs.items(), key=lambda kv: kv[1])
    if sum(needs.values()) > budget:
        total = sum(needs.values()) / MIB
        raise ConfigError(
            f"{key}: this configuration would need about {_count(total)} MiB "
            f"({_count(worst / MIB)} MiB here), more than sar.max_memory_mb = "
            f"{settings.sar.max_memory_mb:,.0f}; use a coarser value or raise the budget")
