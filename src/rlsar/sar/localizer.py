"""Incremental per-tag localization: preprocessing, holograms, estimates (thesis §3.2).

A :class:`Localizer` keeps, for each target tag, its global hologram P_m of
eq. 3.9 and the antenna positions of the reads it used. Each call to
:meth:`Localizer.update` preprocesses one scan, adds each new coherent
group's hologram weighted by its own maximum, and re-estimates only the tags
that received reads: nothing is recomputed from the start of the session.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from rlsar.config import Settings
from rlsar.records import ScanLog
from rlsar.sar.confidence import confidence_interval, dilution_of_precision, is_converged
from rlsar.sar.hologram import KERNELS, VoxelGrid
from rlsar.sar.preprocess import CoherentGroups, prepare


@dataclass(frozen=True)
class TagEstimate:
    """A tag's current estimate and its confidence (thesis eq. 3.10–3.13).

    ``position`` is ``None`` while the tag has no valid coherent group; then
    the interval and DoP are infinite and the tag is not converged.
    """

    epc: str
    position: tuple[float, float, float] | None
    interval: tuple[float, float, float]
    dop: float
    converged: bool
    reads: int
    used_reads: int

    def to_json(self) -> dict[str, Any]:
        """The SPEC.md ``rlsar localize`` entry for this tag (nulls where unknown)."""
        pos = self.position
        return {
            "epc": self.epc,
            "x": None if pos is None else round(pos[0], 6),
            "y": None if pos is None else round(pos[1], 6),
            "z": None if pos is None else round(pos[2], 6),
            "cx": _finite_or_none(self.interval[0]),
            "cy": _finite_or_none(self.interval[1]),
            "cz": _finite_or_none(self.interval[2]),
            "dop": _finite_or_none(self.dop),
            "converged": self.converged,
            "reads": self.reads,
        }


def _finite_or_none(value: float) -> float | None:
    return round(float(value), 6) if np.isfinite(value) else None


@dataclass
class _TagState:
    hologram: np.ndarray
    reads: int = 0
    antenna_parts: list[np.ndarray] = field(default_factory=list)
    groups: list[CoherentGroups] = field(default_factory=list)
    weights: list[np.ndarray] = field(default_factory=list)
    estimate: TagEstimate | None = None

    def antenna_xyz(self) -> np.ndarray:
        if len(self.antenna_parts) > 1:
            self.antenna_parts = [np.concatenate(self.antenna_parts)]
        return self.antenna_parts[0] if self.antenna_parts else np.zeros((0, 3))


class Localizer:
    """Per-tag SAR localization that grows scan by scan (thesis §3.2.2–§3.2.4).

    Args:
        settings: the run's settings (region, grid, radio, sar, convergence).
        targets: the target set S_t (eq. 3.4); ``None`` makes every EPC seen a target.
    """

    def __init__(self, settings: Settings, targets: Iterable[str] | None = None) -> None:
        self.settings = settings
        self.grid = VoxelGrid.from_settings(settings.region, settings.grid)
        self.points = self.grid.points()
        self._kernel = KERNELS[settings.sar.kernel]
        self._fixed_targets = targets is not None
        self._tags: dict[str, _TagState] = {}
        self.unplaced_reads = 0
        for epc in targets or ():
            self._state(epc)

    @property
    def targets(self) -> list[str]:
        """The target EPCs, in the order they became targets."""
        return list(self._tags)

    def _state(self, epc: str) -> _TagState:
        state = self._tags.get(epc)
        if state is None:
            state = _TagState(np.zeros(self.grid.size))
            self._tags[epc] = state
        return state

    def update(self, log: ScanLog) -> list[TagEstimate]:
        """Add one scan's reads and return every target's estimate."""
        targets = list(self._tags) if self._fixed_targets else None
        prepared = prepare(log.reads, log.feedback, self.settings, targets)
        self.unplaced_reads += prepared.unplaced_reads
        touched: set[str] = set()
        for epc, count in prepared.reads_per_tag.items():
            self._state(epc).reads += count
            touched.add(epc)
        for epc, groups in prepared.groups.items():
            state = self._state(epc)
            per_group = self._kernel(self.points, groups)
            weights = per_group.max(axis=1)
            state.hologram += weights @ per_group  # eq. 3.9
            state.antenna_parts.append(groups.positions)
            if self.settings.sar.refine:
                state.groups.append(groups)
                state.weights.append(weights)
        for epc in touched:
            self._tags[epc].estimate = None
        return self.estimates()

    def estimates(self) -> list[TagEstimate]:
        """Every target's current estimate, in target order."""
        return [self._estimate(epc, state) for epc, state in self._tags.items()]

    def hologram(self, epc: str) -> np.ndarray:
        """The global hologram P_m of a tag (eq. 3.9), shaped like the grid."""
        return self._tags[epc].hologram.reshape(self.grid.shape)

    def antenna_positions(self, epc: str) -> np.ndarray:
        """Antenna positions of the reads a tag's hologram used, shape (k, 3) [m]."""
        return self._tags[epc].antenna_xyz()

    def _estimate(self, epc: str, state: _TagState) -> TagEstimate:
        if state.estimate is not None:
            return state.estimate
        antenna = state.antenna_xyz()
        if antenna.shape[0] == 0:
            inf3 = (np.inf, np.inf, np.inf)
            est = TagEstimate(epc, None, inf3, np.inf, False, state.reads, 0)
        else:
            peak = int(np.argmax(state.hologram))  # eq. 3.10
            position = self.grid.point(peak)
            if self.settings.sar.refine:
                position = self._refine(state, position)
            interval = confidence_interval(
                state.hologram, self.grid, self.settings.sar.interval_ratio
            )
            dop = dilution_of_precision(antenna, position)
            converged = is_converged(interval, dop, self.settings.convergence)
            est = TagEstimate(
                epc, (float(position[0]), float(position[1]), float(position[2])),
                interval, dop, converged, state.reads, int(antenna.shape[0]),
            )
        state.estimate = est
        return est

    def _refine(self, state: _TagState, centre: np.ndarray) -> np.ndarray:
        """Sub-voxel peak: the weighted sum of eq. 3.9 on a finer grid around the argmax."""
        f = self.settings.sar.refine_factor
        g = self.settings.grid
        r = self.settings.region
        axes = []
        for c, d, (lo, hi) in zip(centre, (g.dx, g.dy, g.dz), (r.x, r.y, r.z), strict=True):
            axis = c + d * np.arange(-f, f + 1) / f
            axes.append(axis[(axis >= lo - 1e-9) & (axis <= hi + 1e-9)])
        gx, gy, gz = np.meshgrid(*axes, indexing="ij")
        fine = np.column_stack([gx.ravel(), gy.ravel(), gz.ravel()])
        total = np.zeros(fine.shape[0])
        for groups, weights in zip(state.groups, state.weights, strict=True):
            total += weights @ self._kernel(fine, groups)
        return fine[int(np.argmax(total))]
