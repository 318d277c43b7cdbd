"""A tag's estimate and its confidence, as every command reports it (thesis eq. 3.10–3.13)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from rlsar.records.files import finite_or_none

JSON_DIGITS = 6  # decimals of positions [m], intervals [m] and DoP in JSON results (µm)


@dataclass(frozen=True)
class TagEstimate:
    """A tag's current estimate and its confidence (thesis eq. 3.10–3.13).

    ``interval`` (c_x, c_y, c_z) and ``dop`` are the thesis' quantities (the
    −0.75 dB span of voxel centres, eq. 3.11–3.12); ``region`` holds the full
    sizes of the box, centred on ``position``, that holds the tag with the
    configured coverage (:mod:`rlsar.sar.confidence`), scaled from ``half_box``
    and at least the interval of the jackknife's ``spread`` where one was
    summed (:mod:`rlsar.sar.jackknife`). ``converged`` is
    eq. 3.13 on the box ``[convergence] box`` names. ``position`` is ``None``
    while the tag has no valid coherent group; then the interval, region and
    DoP are infinite and the tag is not converged.
    """

    epc: str
    position: tuple[float, float, float] | None
    interval: tuple[float, float, float]
    dop: float
    converged: bool
    reads: int
    used_reads: int
    region: tuple[float, float, float] = (math.inf, math.inf, math.inf)
    combine: str = "clusters"  # how its reads were summed: "clusters", "channels" or "coherent"
    coherence: float = math.nan  # the refined peak over the most it could be (Refined.coherence)
    half_box: tuple[float, float, float] = (math.inf, math.inf, math.inf)  # [m] what region scales
    spread: tuple[float, float, float] = (0.0, 0.0, 0.0)  # [m] the peak's jackknife standard error

    def box(self, which: str) -> tuple[float, float, float]:
        """The sizes eq. 3.13 bounds: ``"interval"`` (the thesis) or ``"region"``."""
        return self.region if which == "region" else self.interval

    def to_json(self) -> dict[str, Any]:
        """The ``rlsar localize`` entry (docs/formats.md) for this tag (nulls where unknown)."""
        pos = self.position
        return {
            "epc": self.epc,
            "x": None if pos is None else round(pos[0], JSON_DIGITS),
            "y": None if pos is None else round(pos[1], JSON_DIGITS),
            "z": None if pos is None else round(pos[2], JSON_DIGITS),
            "cx": finite_or_none(self.interval[0], JSON_DIGITS),
            "cy": finite_or_none(self.interval[1], JSON_DIGITS),
            "cz": finite_or_none(self.interval[2], JSON_DIGITS),
            "dop": finite_or_none(self.dop, JSON_DIGITS),
            "region": {k: finite_or_none(v, JSON_DIGITS) for k, v in zip(("cx", "cy", "cz"),
                                                                        self.region, strict=True)},
            "converged": self.converged,
            "reads": self.reads,
            "combine": self.combine,
        }
