"""An information-driven planner that needs no training (beyond the thesis, §3.3's goal).

Each step it scores straight scans from the antenna to candidate setpoints
by the expected gain in the unconverged tags' information per metre flown,
and takes the best. The gain of a scan for one tag is the trace-normalised
growth of its horizontal Fisher information, the matrix AᵀA of the DoP
(eq. 3.11–3.12), from the reads the scan is expected to give: points along
``SAMPLES_PER_SCAN`` points evenly along the segment, each weighted by the
reader antenna's cos^q pattern (q from the beamwidth, as the simulator's)
toward the tag's estimate (tags far off boresight are read rarely).
An axis of a tag's confidence interval that is still too wide (eq. 3.13)
adds the well-lit aperture the scan would add *along that axis*, since the
interval shrinks when new aperture extends around the tag in that
direction; aperture over ground already flown counts less.
"""

from __future__ import annotations

import math

import numpy as np

from rlsar.config import Settings
from rlsar.planner import MIN_SCAN_M, PlannerState
from rlsar.sim.radio import pattern_exponent

SAMPLES_PER_SCAN = 12  # predicted read positions along a candidate segment
CANDIDATE_STEP_M = 0.25  # [m] spacing of the candidate setpoint grid
READS_PER_M = 600.0  # expected reads per metre close to a tag: 400 reads/s shared, 16.7 mm/s
REVISIT_M = 0.15  # [m] aperture within this of flown ground adds little new information
REVISIT_FLOOR = 0.2  # weight of aperture right over ground already flown (1 for new ground)
MAX_DOP_GAIN = 10.0  # cap of a scan's DoP gain, in units of the DoP bound
MAX_INTERVAL_EXCESS = 5.0  # cap of an interval's width, in units of its bound
UNSEEN_DOP_FACTOR = 10.0  # a tag without a DoP counts as this many DoP bounds
Z_APERTURE_SHARE = 0.5  # share of a scan's lit aperture that narrows c_z (any direction helps)


class GreedyPlanner:
    """Best expected information gain per metre (``--planner greedy``, alias ``info``)."""

    name = "greedy"

    def __init__(self) -> None:
        self._candidates = np.zeros((0, 2))
        self._flown = np.zeros((0, 2))

    def reset(self, settings: Settings, *, rng: np.random.Generator) -> None:
        """Lay the candidate grid over the track."""
        (x0, x1), (y0, y1) = settings.track.x, settings.track.y
        xs = np.linspace(x0, x1, max(2, int(round((x1 - x0) / CANDIDATE_STEP_M)) + 1))
        ys = np.linspace(y0, y1, max(2, int(round((y1 - y0) / CANDIDATE_STEP_M)) + 1))
        gx, gy = np.meshgrid(xs, ys, indexing="ij")
        self._candidates = np.column_stack([gx.ravel(), gy.ravel()])
        self._flown = np.zeros((0, 2))

    def next_setpoint(self, state: PlannerState) -> tuple[float, float]:
        """The candidate with the highest expected gain per metre; its ground counts as flown."""
        best = self.choose(state)
        if any(not e.converged and e.position is not None for e in state.estimates):
            self.flew(state.antenna, best)  # (the sweep before any tag is located never counted)
        return best

    def flew(self, start: tuple[float, float], end: tuple[float, float]) -> None:
        """Count the straight scan from ``start`` to ``end`` as ground flown (aperture it has)."""
        frac = (np.arange(SAMPLES_PER_SCAN) + 0.5) / SAMPLES_PER_SCAN
        a, b = np.asarray(start, dtype=float), np.asarray(end, dtype=float)
        self._flown = np.vstack([self._flown, a + frac[:, None] * (b - a)])

    def choose(self, state: PlannerState) -> tuple[float, float]:
        """The candidate with the highest expected gain per metre, nothing recorded (an expert's label)."""
        s = state.settings
        track = s.track
        todo = [e for e in state.estimates if not e.converged and e.position is not None]
        antenna = np.asarray(state.antenna, dtype=float)
        if not todo:  # nothing located yet to aim at: sweep to the farthest corner
            corners = self._candidates[[0, -1]]
            far = corners[np.argmax(np.linalg.norm(corners - antenna, axis=1))]
            return (float(far[0]), float(far[1]))
        extra = np.array([[min(max(e.position[0], track.x[0]), track.x[1]),
                           min(max(e.position[1], track.y[0]), track.y[1])] for e in todo])
        candidates = np.vstack([self._candidates, extra])
        length = np.linalg.norm(candidates - antenna, axis=1)
        n_samples = SAMPLES_PER_SCAN
        frac = (np.arange(n_samples) + 0.5) / n_samples
        pts = antenna[None, None, :] + frac[None, :, None] * (candidates - antenna)[:, None, :]
        seg_len = np.maximum(length, 1e-9) / n_samples  # [m] of path per sample
        direction = np.abs(candidates - antenna) / np.maximum(length, 1e-9)[:, None]
        novelty = self._novelty(pts)
        gain = np.zeros(candidates.shape[0])
        c = s.convergence
        q = pattern_exponent(s.sim.beamwidth_deg)
        for e in todo:
            tag = np.asarray(e.position)
            d = np.concatenate([pts - tag[None, None, :2],
                                np.full(pts.shape[:2] + (1,), track.antenna_z - tag[2])], axis=2)
            r = np.linalg.norm(d, axis=2)
            weight = (d[:, :, 2] / r) ** q * READS_PER_M * seg_len[:, None]
            weight = weight * novelty
            ax, ay = d[:, :, 0] / r, d[:, :, 1] / r
            sxx = (weight * ax * ax).sum(axis=1)
            syy = (weight * ay * ay).sum(axis=1)
            sxy = (weight * ax * ay).sum(axis=1)
            # current information, from the DoP: tr(Q) = DoP², for an isotropic AᵀA = (2/DoP²) I
            base = 2.0 / (e.dop**2) if math.isfinite(e.dop) and e.dop > 0 else 0.0
            # DoP² after the scan, for AᵀA = base/2 I + new
            a11, a22 = base / 2 + sxx, base / 2 + syy
            det = a11 * a22 - sxy**2
            dop_after = np.sqrt(np.where(det > 0, (a11 + a22) / np.maximum(det, 1e-300), np.inf))
            dop_now = e.dop if math.isfinite(e.dop) else UNSEEN_DOP_FACTOR * c.dop
            dop_gain = np.clip((dop_now - np.minimum(dop_after, dop_now)) / c.dop, 0,
                               MAX_DOP_GAIN)
            lit = weight.sum(axis=1) / READS_PER_M  # metres of well-lit new aperture
            for axis, (width, bound) in enumerate(zip(e.box(c.box), (c.cx, c.cy, c.cz),
                                                      strict=True)):
                excess = min(width / bound, MAX_INTERVAL_EXCESS) if width >= bound else 0.0
                along = direction[:, axis] if axis < 2 else Z_APERTURE_SHARE
                gain += excess * lit * along
            gain += dop_gain
        score = gain / np.maximum(length, MIN_SCAN_M)  # a short scan costs as much as MIN_SCAN_M
        score[length < 1e-6] = -np.inf
        best = candidates[int(np.argmax(score))]
        return (float(best[0]), float(best[1]))

    def _novelty(self, pts: np.ndarray) -> np.ndarray:
        """1 for ground never flown, falling toward REVISIT_FLOOR on ground already flown, (C, S)."""
        if self._flown.shape[0] == 0:
            return np.ones(pts.shape[:2])
        flat = pts.reshape(-1, 2)
        near = np.full(flat.shape[0], np.inf)
        for chunk in np.array_split(self._flown, max(1, self._flown.shape[0] // 256)):
            dist = np.linalg.norm(flat[:, None, :] - chunk[None, :, :], axis=2).min(axis=1)
            near = np.minimum(near, dist)
        return (1.0 - (1.0 - REVISIT_FLOOR) * np.exp(-((near / REVISIT_M) ** 2))).reshape(pts.shape[:2])
