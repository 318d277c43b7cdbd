"""A site calibration from surveyed tags (``rlsar calibrate site``), beyond the thesis.

A store surveys a few *reference tags* (their true positions in ``scene.json``)
and records a few sessions. Two things the packaged configurations took from
simulation are then measured on the site's own reads:

- **The antenna's phase centre** relative to the carriage position the track
  reports (``[track] antenna_offset_m``). At a tag's true position p the phase
  of eq. 3.6 predicts each read: φ_k ≈ 2 k_k |a_k + δ − p| + θ, θ one unknown
  per coherent group (tag, port, channel). The offset δ is the one under which
  the reads line up best: it maximises Σ_g |Σ_{k∈g} e^{j m(φ_k − 2 k_k r_k(δ))}|
  (m = 2 for a π-ambiguous reader), the hologram of eq. 3.8 evaluated at the
  truth. Horizontal axes along which the aperture does not extend (across a
  line scan) are not observable and keep their offset of 0. An offset that
  does not lower the reference tags' mean error by ``MIN_GAIN_M`` is not kept:
  the reads can line up better under a shift that multipath or the tags' own
  phase asks for, while the estimates get no better.
- **The region's spread**, per axis, by split-conformal calibration: each
  half-size is a mix of the hologram's box scaled and a margin in metres
  (:func:`fit_spread`), and one common factor makes the joint score (the worst
  axis) hold ``level`` of the reference tags with the finite-sample rank
  ⌈(n + 1)·level⌉.

Leave-one-recording-out: each recording is localized with the phase centre
and spread fitted on the others, and the region's coverage and the error on
its reference tags are reported. (The others' scores come from estimates made
with the phase centre fitted on all recordings: a small optimism, named in the
report.)
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rlsar.config import SPEED_OF_LIGHT, Settings
from rlsar.errors import InputDataError
from rlsar.experiments.site_spread import Spread, TagScore, fit_spread, held, with_site
from rlsar.records import ScanLog, read_recording, read_scene
from rlsar.sar.localizer import Localizer
from rlsar.sar.preprocess import synchronise

OFFSET_SPAN_M = 0.2  # [m] the phase centre is searched this far from the carriage, per axis
OFFSET_STEPS_M = (0.01, 0.002)  # [m] coarse then fine search steps
MIN_APERTURE_M = 0.05  # [m] an axis the antenna moved less along is not fitted
MAX_READS = 60_000  # reads the offset search uses at most (an even subsample, seeded)
MIN_GAIN_M = 0.002  # [m] a phase centre is kept only when it lowers the mean error this much


@dataclass(frozen=True)
class SiteRecording:
    """One recording and the surveyed true positions [m] of the reference tags it heard."""

    name: str
    log: ScanLog
    truth: dict[str, tuple[float, float, float]]


def load_recordings(folders: Sequence[str | Path], settings: Settings) -> list[SiteRecording]:
    """Read each recording and its ``scene.json``; bad input is one InputDataError naming it."""
    out = []
    for folder in folders:
        folder = Path(folder)
        log, _ = read_recording(folder)
        if len(log.feedback) < 2:
            raise InputDataError(f"{folder}: feedback holds {len(log.feedback)} position rows; a "
                                 f"site fit needs the antenna's positions while it read")
        scene_path = folder / "scene.json"
        if not scene_path.exists():
            raise InputDataError(f"{scene_path}: not found; a site recording needs the surveyed "
                                 f"positions of its reference tags")
        scene = read_scene(scene_path)
        region = settings.region
        heard = set(log.reads.epc.tolist())
        truth = {}
        for tag in scene.tags:
            inside = all(lo - 1e-9 <= v <= hi + 1e-9
                         for v, (lo, hi) in zip((tag.x, tag.y, tag.z), (region.x, region.y, region.z),
                                                strict=True))
            if not inside:
                raise InputDataError(
                    f"{scene_path}: surveyed tag {tag.epc} at ({tag.x:g}, {tag.y:g}, {tag.z:g}) m is "
                    f"outside the region x {list(region.x)}, y {list(region.y)}, z {list(region.z)} "
                    f"of the configuration: wrong units, or a region that misses it")
            if tag.epc in heard:
                truth[tag.epc] = (tag.x, tag.y, tag.z)
        out.append(SiteRecording(str(folder), log, truth))
    if not any(r.truth for r in out):
        raise InputDataError(f"{', '.join(str(f) for f in folders)}: no surveyed tag was heard in "
                             f"any recording (the EPCs of scene.json never appear in "
                             f"measurements.csv)")
    return out


@dataclass(frozen=True)
class _Reads:
    """The reference tags' reads, pooled: antenna (carriage) positions, truth, phase, k, group."""

    antenna: np.ndarray  # (n, 3) [m]
    truth: np.ndarray  # (n, 3) [m]
    phase: np.ndarray  # [rad]
    wavenumber: np.ndarray  # 2π f / c [rad/m]
    group: np.ndarray  # index of the (recording, tag, port, channel) group


def _pooled(recordings: Sequence[SiteRecording], settings: Settings, seed: int = 0) -> _Reads:
    parts = []
    groups: dict[tuple, int] = {}
    for r_index, rec in enumerate(recordings):
        reads = rec.log.reads
        mine = np.isin(reads.epc, list(rec.truth))
        reads = reads.take(mine)
        xy, placed = synchronise(reads.t, rec.log.feedback)
        reads = reads.take(placed)
        if not len(reads):
            continue
        truth = np.array([rec.truth[e] for e in reads.epc.tolist()])
        channel = np.round(reads.frequency_hz / 1e3).astype(np.int64)
        keys = zip(reads.epc.tolist(), reads.antenna.tolist(), channel.tolist(), strict=True)
        group = np.array([groups.setdefault((r_index, *k), len(groups)) for k in keys])
        antenna = np.column_stack([xy, np.full(len(xy), settings.track.antenna_z)])
        parts.append((antenna, truth, reads.phase_rad, 2 * math.pi * reads.frequency_hz / SPEED_OF_LIGHT,
                      group))
    pooled = _Reads(*(np.concatenate([p[i] for p in parts]) for i in range(5)))
    if len(pooled.phase) > MAX_READS:
        keep = np.sort(np.random.default_rng(seed).choice(len(pooled.phase), MAX_READS, replace=False))
        pooled = _Reads(*(getattr(pooled, f.name)[keep] for f in dataclasses.fields(pooled)))
    return pooled


def _alignment(reads: _Reads, offset: np.ndarray, m: float, n_groups: int) -> float:
    """Σ over groups of |Σ e^{j m (φ − 2 k r(δ))}|, over the reads: 1 when every group lines up."""
    r = np.linalg.norm(reads.antenna + offset - reads.truth, axis=1)
    z = np.exp(1j * m * (reads.phase - 2.0 * reads.wavenumber * r))
    sums = np.bincount(reads.group, z.real, n_groups) + 1j * np.bincount(reads.group, z.imag, n_groups)
    return float(np.abs(sums).sum() / len(reads.phase))


def observable_axes(recordings: Sequence[SiteRecording]) -> tuple[bool, bool, bool]:
    """Which offsets the apertures reveal: x and y where the antenna moved along them; z always.

    The tags lie below the antenna, so a height offset changes every range to first order
    even from a line scan; an offset across a line scan changes them only to second order.
    """
    x = np.concatenate([r.log.feedback.x for r in recordings])
    y = np.concatenate([r.log.feedback.y for r in recordings])
    return (bool(np.ptp(x) >= MIN_APERTURE_M), bool(np.ptp(y) >= MIN_APERTURE_M), True)


def fit_phase_centre(recordings: Sequence[SiteRecording], settings: Settings,
                     axes: tuple[bool, bool, bool]) -> tuple[tuple[float, float, float], float, float]:
    """The phase-centre offset δ [m] (coordinate search), with the alignment at 0 and at δ.

    A line aperture (the antenna moved along one axis) leaves the horizontal offset across it
    unresolved: only the axes :func:`observable_axes` names are searched.
    """
    reads = _pooled(recordings, settings)
    m = 2.0 if settings.radio.phase_range == "pi" else 1.0
    n_groups = int(reads.group.max()) + 1
    offset = np.zeros(3)
    at_zero = _alignment(reads, offset, m, n_groups)
    best = at_zero
    for step, span in zip(OFFSET_STEPS_M, (OFFSET_SPAN_M, 5 * OFFSET_STEPS_M[0]), strict=True):
        for _ in range(3):  # coordinate passes
            for axis in range(3):
                if not axes[axis]:
                    continue
                centre = offset[axis]
                for value in np.arange(centre - span, centre + span + step / 2, step):
                    trial = offset.copy()
                    trial[axis] = value
                    score = _alignment(reads, trial, m, n_groups)
                    if score > best + 1e-12:
                        best, offset = score, trial
    return (float(offset[0]), float(offset[1]), float(offset[2])), at_zero, best


def score_recording(rec: SiteRecording, settings: Settings) -> list[TagScore]:
    """Localize one recording's reference tags; every one located gives a score."""
    out = []
    for e in Localizer(settings, sorted(rec.truth)).update(rec.log):
        if e.position is None or not all(math.isfinite(v) for v in e.region):
            continue
        half = e.half_box
        err = np.subtract(e.position, rec.truth[e.epc])
        out.append(TagScore(rec.name, e.epc, tuple(float(v) for v in err),
                            tuple(float(v) for v in half), float(e.coherence), e.spread))
    return out


@dataclass(frozen=True)
class SiteFit:
    """What ``calibrate site`` fitted and how it held when each recording was left out."""

    base: str
    recordings: int
    tags: int  # located reference-tag sightings the spread was fitted on
    level: float
    axes: tuple[bool, bool, bool]
    offset: tuple[float, float, float]
    alignment: tuple[float, float]  # at no offset, at the fitted one
    spread: Spread
    loro: tuple[tuple[str, int, int, float], ...]  # (recording, tags located, held, mean error)
    base_held: float  # the base configuration's coverage on the same tags
    base_error: float

    @property
    def loro_coverage(self) -> float:
        """The share of left-out reference tags the region held."""
        total = sum(n for _, n, _, _ in self.loro)
        return sum(h for _, _, h, _ in self.loro) / total if total else math.nan

    @property
    def loro_error(self) -> float:
        """The mean 3D error [m] of the left-out reference tags."""
        total = sum(n for _, n, _, _ in self.loro)
        return sum(n * e for _, n, _, e in self.loro) / total if total else math.nan

    @property
    def keeps_base(self) -> bool:
        """Whether the layer keeps the base's own spread.

        It does where that spread held these tags at least as often as the fit held them
        left out: three sessions of a room can fit worse than none.
        """
        return bool(self.loro) and self.base_held >= self.loro_coverage

    def toml(self) -> str:
        """The layer that extends the base configuration, a comment block first."""
        names = "xyz"
        fitted = ", ".join(names[i] for i in range(3) if self.axes[i])
        centre = (f"axes fitted {fitted}" if fitted else
                  f"none kept (an offset did not lower the reference tags' error by "
                  f"{MIN_GAIN_M * 1000:g} mm)")
        lines = [
            f"# rlsar calibrate site: fitted on {self.tags} located reference-tag sightings in "
            f"{self.recordings} recordings",
            f"# phase centre: {centre}; the reads' alignment at the truth "
            f"{self.alignment[0]:.3f} with no offset, {self.alignment[1]:.3f} with it",
            f"# region: split-conformal at level {self.level:g}, per axis (factors "
            f"{', '.join(f'{v:.2f}' for v in self.spread.factors)}; margins "
            f"{', '.join(f'{v:.3f}' for v in self.spread.margins)} m)",
            f"# leave-one-recording-out: the region held {self.loro_coverage:.1%} of the left-out "
            f"reference tags; mean error {self.loro_error:.3f} m",
            f"# the base configuration on the same tags: held {self.base_held:.1%}, mean error "
            f"{self.base_error:.3f} m",
            "# (the left-out recording's own phase centre and spread are fitted without it; the "
            "others' scores come from estimates with the offset fitted on all)",
            f'extends = "{self.base}"',
            "",
            "[track]",
            f"antenna_offset_m = [{', '.join(f'{v:.4f}' for v in self.offset)}]",
            "",
            "[sar]",
        ]
        if self.keeps_base:
            lines[6:6] = ["# the base's spread is kept: it held at least as many of these tags as the fit "
                          "held left out"]
            lines += [f'region_source = "simulation (a site check on {self.tags} reference-tag '
                      f'sightings held {self.base_held:.1%})"', ""]
            return "\n".join(lines)
        lines += [
            f"region_sigma = {self.spread.sigma:.4f}",
            f"region_axis_factors = [{', '.join(f'{v:.4f}' for v in self.spread.factors)}]",
            f"region_margin_m = [{', '.join(f'{v:.4f}' for v in self.spread.margins)}]",
            f'region_source = "site: {self.tags} reference-tag sightings in {self.recordings} '
            f'recordings, {self.loro_coverage:.1%} held left out"',
            "region_coherence = []",
            "region_sigmas = []",
            "",
        ]
        return "\n".join(lines)


def _mean_error(scores: dict[str, list[TagScore]]) -> float:
    errors = [float(np.linalg.norm(t.error)) for v in scores.values() for t in v]
    return float(np.mean(errors)) if errors else math.inf


def calibrate_site(base: str, settings: Settings, folders: Sequence[str | Path], *,
                   level: float = 0.95) -> SiteFit:
    """Fit the phase centre and the region's spread on surveyed recordings (module docstring)."""
    recordings = load_recordings(folders, settings)
    axes = observable_axes(recordings)
    offset, at_zero, aligned = fit_phase_centre(recordings, settings, axes)
    base_by = {r.name: score_recording(r, settings) for r in recordings}
    base_scores = [s for v in base_by.values() for s in v]
    if not base_scores:
        raise InputDataError("no reference tag was located in any recording: the reads do not "
                             "localize them (check the region and the reader's phase convention)")
    scores = {r.name: score_recording(r, with_site(settings, offset)) for r in recordings}
    if _mean_error(scores) > _mean_error(base_by) - MIN_GAIN_M:
        # the reads lined up better, the estimates did not improve: multipath or the tags' own
        # phase, not the antenna, moved the peak (seen in simulation, which has no offset)
        offset, axes, scores = (0.0, 0.0, 0.0), (False, False, False), base_by
    spread = fit_spread([s for v in scores.values() for s in v], level, settings.sar.region_level)
    loro = []
    for rec in recordings if len(recordings) > 1 else ():
        others = [r for r in recordings if r.name != rec.name]
        rest = [s for r in others for s in scores[r.name]]
        if not rest or not rec.truth:
            continue
        own_offset = fit_phase_centre(others, settings, axes)[0] if any(axes) else offset
        left_out = with_site(settings, own_offset, fit_spread(rest, level, settings.sar.region_level))
        mine = score_recording(rec, left_out)
        errors = [float(np.linalg.norm(s.error)) for s in mine]
        loro.append((rec.name, len(mine), sum(held(s, left_out) for s in mine),
                     float(np.mean(errors)) if errors else math.nan))
    return SiteFit(
        base, len(recordings), sum(len(v) for v in scores.values()), level, axes, offset,
        (at_zero, aligned), spread, tuple(loro),
        float(np.mean([held(s, settings) for s in base_scores])) if base_scores else math.nan,
        float(np.mean([np.linalg.norm(s.error) for s in base_scores])) if base_scores else math.nan)
