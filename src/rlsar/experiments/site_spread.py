"""The region's spread on a site's reference tags (``rlsar calibrate site``): scores and the fit.

Each located reference tag gives a :class:`TagScore`: its error and the box its region
scales. :func:`fit_spread` fits, by split-conformal calibration, the spread that makes the
region hold a level of them; :func:`held` says whether a configuration's region holds one.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from statistics import NormalDist

import numpy as np

from rlsar.config import Settings
from rlsar.sar.confidence import region_sizes


@dataclass(frozen=True)
class TagScore:
    """One located reference tag: its error [m] per axis, the box's half-sizes [m], coherence.

    ``spread`` is the peak's jackknife standard error [m] (:mod:`rlsar.sar.jackknife`), zeros
    where none was summed.
    """

    recording: str
    epc: str
    error: tuple[float, float, float]
    half_box: tuple[float, float, float]
    coherence: float
    spread: tuple[float, float, float] = (0.0, 0.0, 0.0)

    @property
    def scores(self) -> np.ndarray:
        """|error| over the box's half-size along x, y, z."""
        return np.abs(np.asarray(self.error)) / np.maximum(np.asarray(self.half_box), 1e-9)


def _z(level: float) -> float:
    """The normal quantile region_scale applies at ``level`` (each axis holding level^(1/3))."""
    return NormalDist().inv_cdf((1.0 + level ** (1.0 / 3.0)) / 2.0)


def _rank_quantile(values: np.ndarray, level: float) -> float:
    """Split-conformal quantile: the ⌈(n + 1)·level⌉-th smallest (the largest when beyond n)."""
    ordered = np.sort(values)
    k = min(len(ordered), math.ceil((len(ordered) + 1) * level))
    return float(ordered[k - 1])


@dataclass(frozen=True)
class Spread:
    """The region's fitted shape: half-size along axis a = k·f_a·box_a + m_a, k = σ·z(level)."""

    sigma: float
    factors: tuple[float, float, float]
    margins: tuple[float, float, float]  # [m]


def fit_spread(scores: Sequence[TagScore], level: float, region_level: float) -> Spread:
    """The spread that makes the region hold ``level`` of the tags, as small as it can be.

    Each axis' half-size is t·((1 − w)·r_a·box_a + w·e_a): r_a the ``level`` quantile of
    |error| / box along the axis, e_a that of |error|, w the mix between a box the hologram
    sizes and a margin the site's errors size, t the split-conformal factor of the joint
    score (the worst axis). w is chosen among 0, 0.1 … 0.9 for the smallest mean region
    (each axis over its e_a): on real reads the hologram's box can be centimetres where the
    error is decimetres, and a pure ratio then asks for metres. The jackknife's interval
    (``[sar] region_jackknife_blocks``) earns no credit here: it is not summed where the
    fitted region is past eq. 3.13's bounds, and on AdaRF's sessions of eight channels it
    held far fewer tags than on the training sessions of one (a fit that counted on it held
    33 % of D2's test tags, not 81 %), so the fitted spread alone holds the level.
    """
    err = np.abs(np.array([t.error for t in scores]))
    box = np.maximum(np.array([t.half_box for t in scores]), 1e-6)
    ratio = np.maximum(np.quantile(err / box, level, axis=0), 1e-3)
    size = np.maximum(np.quantile(err, level, axis=0), 1e-4)
    best = None
    for w in np.arange(0.0, 0.95, 0.1):
        unit = (1 - w) * ratio * box + w * size  # per tag and axis, before the factor t
        t = _rank_quantile(np.max(err / unit, axis=1), level)
        cost = float(np.mean(np.sum(t * unit / size, axis=1)))
        if best is None or cost < best[0] - 1e-12:
            best = (cost, w, t)
    _, w, t = best
    top = float(ratio.max())
    return Spread(t * (1 - w) * top / _z(region_level),
                  tuple(float(v / top) for v in ratio),  # type: ignore[arg-type]
                  tuple(float(t * w * v) for v in size))  # type: ignore[arg-type]


def with_site(settings: Settings, offset: Sequence[float], spread: Spread | None = None) -> Settings:
    """The settings with a fitted phase centre and, when given, a fitted spread (one bin)."""
    out = settings.replace("track", antenna_offset_m=tuple(float(v) for v in offset))
    if spread is not None:
        out = out.replace("sar", region_sigma=spread.sigma, region_axis_factors=spread.factors,
                          region_margin_m=spread.margins, region_coherence=(), region_sigmas=())
    return out


def held(score: TagScore, settings: Settings) -> bool:
    """Whether the region the settings give this tag's box holds its true position."""
    half = np.asarray(region_sizes(score.half_box, settings.sar, score.coherence, score.spread)) / 2
    return bool(np.all(np.abs(score.error) <= half + 1e-12))
