"""Candidate scans and what each is expected to teach about the open tags (greedy's terms).

A candidate is a straight scan from the antenna to a setpoint: a point of a
``CANDIDATE_STEP_M`` grid over the track, or the point over an open located
tag. For each, :func:`scan_terms` predicts the reads along ``SAMPLES_PER_SCAN``
points of the segment, each weighted by the reader antenna's cos^q pattern
toward every open tag's estimate and by how new the ground is, and sums over
the tags:

- the drop of the horizontal DoP (eq. 3.11–3.12) the reads would give,
  in units of the DoP bound of eq. 3.13, capped at ``MAX_DOP_GAIN`` per tag;
- for each axis of a tag's box still wider than its eq. 3.13 bound, the
  well-lit new aperture the scan adds along that axis, times how many
  bounds too wide it is (height: ``Z_APERTURE_SHARE`` of any direction);
- the well-lit new aperture itself.

The greedy planner takes the best sum per metre; the candidate policy
(:mod:`rlsar.planning.scorer`) learns its own score from the same terms.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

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


def candidate_grid(settings: Settings) -> np.ndarray:
    """The grid setpoints over the track, (G, 2), x-major, ``CANDIDATE_STEP_M`` apart at most."""
    (x0, x1), (y0, y1) = settings.track.x, settings.track.y
    xs = np.linspace(x0, x1, max(2, int(round((x1 - x0) / CANDIDATE_STEP_M)) + 1))
    ys = np.linspace(y0, y1, max(2, int(round((y1 - y0) / CANDIDATE_STEP_M)) + 1))
    gx, gy = np.meshgrid(xs, ys, indexing="ij")
    return np.column_stack([gx.ravel(), gy.ravel()])


def open_located(state: PlannerState) -> list:
    """The estimates a scan can still teach something: not converged, located."""
    return [e for e in state.estimates if not e.converged and e.position is not None]


def candidate_setpoints(state: PlannerState, grid: np.ndarray) -> np.ndarray:
    """The grid, then the point over each open located tag (clipped to the track), (C, 2)."""
    track = state.settings.track
    extra = np.array([[min(max(e.position[0], track.x[0]), track.x[1]),
                       min(max(e.position[1], track.y[0]), track.y[1])]
                      for e in open_located(state)]).reshape(-1, 2)
    return np.vstack([grid, extra])


def scan_samples(start: tuple[float, float], end: tuple[float, float]) -> np.ndarray:
    """The ``SAMPLES_PER_SCAN`` points that stand for a straight scan, (S, 2)."""
    frac = (np.arange(SAMPLES_PER_SCAN) + 0.5) / SAMPLES_PER_SCAN
    a, b = np.asarray(start, dtype=float), np.asarray(end, dtype=float)
    return a + frac[:, None] * (b - a)


def flown_after_tau_init(state: PlannerState) -> np.ndarray:
    """The samples of every planner step flown so far (each step adds one vertex), (F, 2)."""
    path = state.path[len(state.path) - 1 - state.step:] if state.step and state.path else ()
    return np.vstack([np.zeros((0, 2)), *(scan_samples(a, b) for a, b in zip(path[:-1], path[1:],
                                                                             strict=True))])


def novelty(pts: np.ndarray, flown: np.ndarray) -> np.ndarray:
    """1 for ground never flown, falling toward REVISIT_FLOOR over ``flown`` samples, (C, S)."""
    if flown.shape[0] == 0:
        return np.ones(pts.shape[:2])
    flat = pts.reshape(-1, 2)
    near = np.full(flat.shape[0], np.inf)
    for chunk in np.array_split(flown, max(1, flown.shape[0] // 256)):
        dist = np.linalg.norm(flat[:, None, :] - chunk[None, :, :], axis=2).min(axis=1)
        near = np.minimum(near, dist)
    return (1.0 - (1.0 - REVISIT_FLOOR) * np.exp(-((near / REVISIT_M) ** 2))).reshape(pts.shape[:2])


@dataclass(frozen=True)
class ScanTerms:
    """What each candidate scan is expected to give the open located tags, summed over them.

    Attributes:
        length_m: the scan's length (C,) [m].
        gain: greedy's information gain, DoP drop plus aperture on wide axes (C,).
        dop: the DoP drop part of ``gain`` (C,).
        aperture: the x, y and height aperture parts of ``gain`` (C, 3).
        lit_m: metres of well-lit new aperture, summed over the tags (C,).
        lit_tags: open located tags the scan lights with at least a tenth of a metre (C,).
        newness: mean novelty of the scan's ground (C,), 1 for ground never flown.
    """

    length_m: np.ndarray
    gain: np.ndarray
    dop: np.ndarray
    aperture: np.ndarray
    lit_m: np.ndarray
    lit_tags: np.ndarray
    newness: np.ndarray

    @property
    def score(self) -> np.ndarray:
        """Greedy's score: gain per metre, a short scan costing as much as MIN_SCAN_M; −∞ for none."""
        score = self.gain / np.maximum(self.length_m, MIN_SCAN_M)
        score[self.length_m < 1e-6] = -np.inf
        return score


def scan_terms(state: PlannerState, candidates: np.ndarray, flown: np.ndarray) -> ScanTerms:
    """The expected terms of the straight scans from the antenna to each candidate (module doc)."""
    s = state.settings
    track, c = s.track, s.convergence
    antenna = np.asarray(state.antenna, dtype=float)
    length = np.linalg.norm(candidates - antenna, axis=1)
    frac = (np.arange(SAMPLES_PER_SCAN) + 0.5) / SAMPLES_PER_SCAN
    pts = antenna[None, None, :] + frac[None, :, None] * (candidates - antenna)[:, None, :]
    seg_len = np.maximum(length, 1e-9) / SAMPLES_PER_SCAN  # [m] of path per sample
    direction = np.abs(candidates - antenna) / np.maximum(length, 1e-9)[:, None]
    new = novelty(pts, flown)
    n = candidates.shape[0]
    gain, dop, lit_m, lit_tags = (np.zeros(n) for _ in range(4))
    aperture = np.zeros((n, 3))
    q = pattern_exponent(s.sim.beamwidth_deg)
    for e in open_located(state):
        tag = np.asarray(e.position)
        d = np.concatenate([pts - tag[None, None, :2],
                            np.full(pts.shape[:2] + (1,), track.antenna_z - tag[2])], axis=2)
        r = np.linalg.norm(d, axis=2)
        weight = (d[:, :, 2] / r) ** q * READS_PER_M * seg_len[:, None] * new
        ax, ay = d[:, :, 0] / r, d[:, :, 1] / r
        sxx = (weight * ax * ax).sum(axis=1)
        syy = (weight * ay * ay).sum(axis=1)
        sxy = (weight * ax * ay).sum(axis=1)
        # current information, from the DoP: tr(Q) = DoP², for an isotropic AᵀA = (2/DoP²) I
        base = 2.0 / (e.dop**2) if math.isfinite(e.dop) and e.dop > 0 else 0.0
        a11, a22 = base / 2 + sxx, base / 2 + syy  # AᵀA after the scan = base/2 I + new
        det = a11 * a22 - sxy**2
        dop_after = np.sqrt(np.where(det > 0, (a11 + a22) / np.maximum(det, 1e-300), np.inf))
        dop_now = e.dop if math.isfinite(e.dop) else UNSEEN_DOP_FACTOR * c.dop
        dop_gain = np.clip((dop_now - np.minimum(dop_after, dop_now)) / c.dop, 0, MAX_DOP_GAIN)
        lit = weight.sum(axis=1) / READS_PER_M  # metres of well-lit new aperture
        for axis, (width, bound) in enumerate(zip(e.box(c.box), (c.cx, c.cy, c.cz), strict=True)):
            excess = min(width / bound, MAX_INTERVAL_EXCESS) if width >= bound else 0.0
            along = direction[:, axis] if axis < 2 else Z_APERTURE_SHARE
            gain += excess * lit * along
            aperture[:, axis] += excess * lit * along
        gain += dop_gain
        dop += dop_gain
        lit_m += lit
        lit_tags += lit >= 0.1
    return ScanTerms(length, gain, dop, aperture, lit_m, lit_tags, new.mean(axis=1))


# The candidate policy's observation (beyond the thesis): one row per candidate scan, then the
# episode's global features. Layout 1:
MAX_CANDIDATES = 288  # rows: a 6 x 2 m track's 225 grid points and 50 tags fit
CANDIDATE_FEATURES = 12  # entries per row, all in [0, 1]
CANDIDATE_GLOBALS = 5  # open share, never-located share, steps left, distance, open located share
CANDIDATE_LAYOUT = 1  # bump when the layout changes; saved with every trained candidate policy
LOG_SCORE_RANGE = 5.0  # the relative log-score row entry spans e^-5 .. 1 of the best score
DISTANCE_SCALE_M = 60.0  # [m] the distance entry is 1 here


def candidate_observation_size() -> int:
    """Length of the candidate observation, MAX_CANDIDATES rows of CANDIDATE_FEATURES + globals."""
    return MAX_CANDIDATES * CANDIDATE_FEATURES + CANDIDATE_GLOBALS


def _squash(x: np.ndarray) -> np.ndarray:
    """X / (1 + x) for x ≥ 0: [0, ∞) onto [0, 1), monotone, so rank survives."""
    x = np.maximum(x, 0.0)
    return x / (1.0 + x)


def candidate_observation(state: PlannerState, grid: np.ndarray | None = None
                          ) -> tuple[np.ndarray, np.ndarray]:
    """The candidate policy's observation (float32) and the setpoints its rows stand for, (K, 2).

    Row k (k < K, the candidates :func:`candidate_setpoints` gives; past
    MAX_CANDIDATES only the best by greedy's score are kept) holds:
    1 (a real row; padding rows are all 0), the length over the track's
    diagonal, greedy's score over the best candidate's (0 where none scores),
    the same as a log ratio over LOG_SCORE_RANGE shifted into [0, 1], the DoP
    drop, x, y and height aperture parts and the lit aperture, each per metre
    (a short scan counted as MIN_SCAN_M) and squashed by x/(1 + x), the share of
    the open located tags it lights, the novelty of its ground (the planner
    steps flown so far, not τ_init) and 1 for a scan to a tag's own point.
    A zero-length candidate (the antenna is there) is padding. No entry names
    a position, so the observation of a state mirrored across the track is
    the same rows.
    """
    s = state.settings
    grid = candidate_grid(s) if grid is None else grid
    candidates = candidate_setpoints(state, grid)
    terms = scan_terms(state, candidates, flown_after_tau_init(state))
    real = terms.length_m >= 1e-6
    keep = np.flatnonzero(real)
    score = terms.score
    if keep.size > MAX_CANDIDATES:
        keep = np.sort(keep[np.argsort(-score[keep], kind="stable")[:MAX_CANDIDATES]])
    per_m = np.maximum(terms.length_m[keep], MIN_SCAN_M)
    best = float(score[keep].max()) if keep.size else 0.0
    kept_score = np.maximum(score[keep], 0.0)
    rel = kept_score / best if best > 0 else np.zeros(keep.size)
    log_rel = (np.clip(np.log((kept_score + 1e-3) / (best + 1e-3)) / LOG_SCORE_RANGE, -1.0, 0.0) + 1.0
               if best > 0 else np.zeros(keep.size))
    (x0, x1), (y0, y1) = s.track.x, s.track.y
    diagonal = math.hypot(x1 - x0, y1 - y0)
    n_open = len(open_located(state))
    rows = np.column_stack([
        np.ones(keep.size), np.minimum(terms.length_m[keep] / diagonal, 1.0), rel, log_rel,
        _squash(terms.dop[keep] / per_m), *(_squash(terms.aperture[keep, a] / per_m) for a in range(3)),
        _squash(terms.lit_m[keep] / per_m), terms.lit_tags[keep] / max(n_open, 1),
        terms.newness[keep], (keep >= grid.shape[0]).astype(float)])
    out = np.zeros(candidate_observation_size(), dtype=np.float32)
    out[:rows.size] = rows.ravel()
    total = max(len(state.estimates), 1)
    open_tags = sum(1 for e in state.estimates if not e.converged)
    unseen = sum(1 for e in state.estimates if not e.converged and e.position is None)
    budget = max(state.max_steps, 1)
    out[MAX_CANDIDATES * CANDIDATE_FEATURES:] = (
        open_tags / total, unseen / total, float(np.clip((budget - state.step) / budget, 0.0, 1.0)),
        min(state.distance_m / DISTANCE_SCALE_M, 1.0), n_open / total)
    return out, candidates[keep]
