"""``rlsar doctor``: what a rig's track and reader are, what is wrong with them, and a test scan.

Each finding is one line, ``ok`` or ``PROBLEM``; a rig is ready when there is
no problem. The optional scan flies one straight line over a tag and measures
what the configuration must say about the reader (docs/hardware.md): the read
rate, whether phase wraps at π or 2π, the sign of phase against distance, and
whether the channels carry different phase offsets.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from rlsar.config import SPEED_OF_LIGHT, Settings
from rlsar.devices.grbl import GrblTrack
from rlsar.errors import RlsarError
from rlsar.records import Move, ScanLog

MIN_COHERENCE = 0.5  # a fit of phase to distance this good or better is a tag's phase
SIGN_MARGIN = 0.1  # and better than the other sign by this much decides the sign
MAX_FIT_READS = 1500  # the fit uses at most this many reads, evenly spaced
OFFSET_SPREAD_RAD = 0.5  # channel offsets spread wider than this call for [sar] combine = "channels"


@dataclass
class Report:
    """The findings, a line each, and the configuration lines the scan suggests."""

    lines: list[str] = field(default_factory=list)
    problems: int = 0
    config: dict[str, dict[str, object]] = field(default_factory=dict)

    def ok(self, text: str) -> None:
        """A finding that needs nothing done."""
        self.lines.append(f"ok       {text}")

    def problem(self, text: str) -> None:
        """A finding that keeps the rig from scanning as configured."""
        self.problems += 1
        self.lines.append(f"PROBLEM  {text}")

    def info(self, text: str) -> None:
        """A fact, neither good nor bad."""
        self.lines.append(f"         {text}")

    @property
    def ready(self) -> bool:
        """No problem was found."""
        return self.problems == 0


def check_track(track: GrblTrack, report: Report) -> bool:
    """The board's version, settings against the config, state and work offset; True when it connected."""
    try:
        track.inspect()
    except RlsarError as exc:
        report.problem(str(exc))
        return False
    s, cfg = track.settings, track.track
    report.ok(f"grbl {track.version} on {track.url} (build options {track.build_options or '-'})")
    reports = "machine positions (MPos)" if s.get("$10", "1").startswith("1") else \
        "work positions (WPos, converted with the work offset)"
    report.info(f"$10={s.get('$10', '?')}: status reports carry {reports}")
    report.info(f"$13={s.get('$13', '?')}, $20={s.get('$20', '?')} (soft limits), "
                f"$22={s.get('$22', '?')} (homing), track.home = {str(cfg.home).lower()}")
    report.info(f"$110/$111 = {s.get('$110', '?')}/{s.get('$111', '?')} mm/min against "
                f"track.speed_mm_min = {cfg.speed_mm_min:g}; $120/$121 = {s.get('$120', '?')}/"
                f"{s.get('$121', '?')} mm/s²")
    for axis, key in ((0, "$130"), (1, "$131")):
        lo, hi = track.machine_space_m(axis)
        report.info(f"{key}={s.get(key, '?')} mm: machine {'xy'[axis]} travel [{lo:g}, {hi:g}] m")
    problems = track.setting_problems()
    for problem in problems:
        report.problem(problem)
    if problems:
        return False
    try:
        track.connect()
    except RlsarError as exc:
        report.problem(str(exc))
        return False
    wco = track.work_offset_mm
    report.ok(f"state Idle at track ({track.position_m[0]:.3f}, {track.position_m[1]:.3f}) m; work "
              f"offset G54+G92 = ({wco[0]:g}, {wco[1]:g}) mm (moves are G53: it changes nothing)")
    return True


SCAN_LENGTH_M = 1.0  # [m] the test scan: this much of the track's middle line, centred


def scan_line(settings: Settings) -> list[Move]:
    """The test scan: to one end of the middle of the track's middle line, then along it, reading."""
    (x0, x1), (y0, y1) = settings.track.x, settings.track.y
    y, xm = (y0 + y1) / 2, (x0 + x1) / 2
    half = min(SCAN_LENGTH_M, x1 - x0) / 2
    speed = settings.track.speed_mm_min
    return [Move(xm - half, y, speed, read=False), Move(xm + half, y, speed, read=True)]


def analyse_scan(log: ScanLog, report: Report) -> None:
    """Read rate, phase range and sign, and channel offsets from a straight scan over one tag."""
    reads, fb = log.reads, log.feedback
    if len(reads) == 0:
        report.problem("the test scan read no tag: place one under the track's middle line")
        return
    epcs, counts = np.unique(reads.epc, return_counts=True)
    tag = epcs[np.argmax(counts)]
    r = reads.take(np.flatnonzero(reads.epc == tag))
    span = float(r.t.max() - r.t.min()) or 1e-9
    report.ok(f"read rate {len(r) / span:.0f} reads/s of tag {tag} ({len(r)} reads over {span:.1f} s)")
    period = 2 * math.pi if float(r.phase_rad.max()) > math.pi + 0.1 else math.pi
    phase_range = "2pi" if period > 4 else "pi"
    report.ok(f"phase range {phase_range} (largest phase {float(r.phase_rad.max()):.2f} rad)")
    # along-track position of every read, from the feedback rows
    s_m = np.interp(r.t, fb.t, fb.x) if np.ptp(fb.x) >= np.ptp(fb.y) else np.interp(r.t, fb.t, fb.y)
    peak = _rssi_peak(s_m, r.rssi_dbm)
    fits = {sign: _fit_range(s_m, r, peak, sign, period) for sign in (1, -1)}
    sign = max(fits, key=lambda k: fits[k][0])
    coherence, h, spread, offsets = fits[sign]
    versus = f"coherence {coherence:.2f} against {fits[-sign][0]:.2f} for the other sign"
    if coherence < MIN_COHERENCE:
        report.problem(f"the phase follows neither sign of distance ({versus}): is a tag under the "
                       f"line, and does the reader report real phase?")
        return
    config: dict[str, dict[str, object]] = {"radio": {"phase_range": phase_range}}
    if coherence - fits[-sign][0] < SIGN_MARGIN:
        report.info(f"phase sign undecided ({versus}): few reads per channel visit; scan slower")
    else:
        config["reader"] = {"phase_sign": sign}
        report.ok(f"phase {'grows' if sign > 0 else 'falls'} with distance (phase_sign = {sign}; "
                  f"{versus}; tag {h:.2f} m from the line)")
    channels = np.unique(r.frequency_hz)
    if channels.size > 1:
        report.ok(f"{channels.size} channels, {channels.min() / 1e6:.2f}–{channels.max() / 1e6:.2f} "
                  f"MHz; per-channel phase offsets spread {spread:.2f} rad (circular std)")
        if spread > OFFSET_SPREAD_RAD:
            config["sar"] = {"combine": "channels"}
        # the reader's offsets as the localizer will see its phase (times phase_sign), from the first
        relative = np.angle(np.exp(1j * (2 * math.pi / period) * sign * (offsets - offsets[0])))
        relative = relative * period / (2 * math.pi)
        report.info("channel offsets, relative to the first (for [sar] combine = \"coherent\" on a "
                    "calibrated rig; listing channels_khz fixes the reader's hop table):")
        report.info("[reader] channels_khz = [" + ", ".join(f"{c / 1e3:.0f}" for c in channels) + "]")
        report.info("[reader] channel_offsets_rad = [" + ", ".join(f"{v:.3f}" for v in relative) + "]")
    else:
        report.ok(f"one channel, {channels[0] / 1e6:.2f} MHz")
        config["radio"]["frequency_hz"] = float(channels[0])
    report.config = config


def _rssi_peak(s_m: np.ndarray, rssi: np.ndarray) -> float:
    """Where along the line the tag is closest: the peak of the smoothed RSSI."""
    order = np.argsort(s_m)
    k = max(1, order.size // 20)
    smooth = np.convolve(rssi[order], np.ones(k) / k, mode="valid")  # no padding to bias the ends
    return float(s_m[order][np.argmax(smooth) + (k - 1) // 2])


def _fit_range(s_m: np.ndarray, r, peak: float, sign: int,
               period: float) -> tuple[float, float, float, np.ndarray]:
    """How well phase = sign·4π·d/λ + one offset per channel fits, over the tag's range and place.

    d = √((s − s₀)² + h²) for trial ranges h and closest points s₀ near the
    RSSI peak; each channel's reads are summed coherently (a one-line
    hologram, thesis eq. 3.8). Returns the best coherence (1: a perfect fit),
    its range h [m], the circular spread of the channels' offsets [rad], and
    each channel's offset [rad] (ascending frequency, the tag's own phase
    included: only their differences are the reader's).
    """
    if s_m.size > MAX_FIT_READS:
        keep = np.linspace(0, s_m.size - 1, MAX_FIT_READS).astype(np.int64)
        s_m, r = s_m[keep], r.take(keep)
    scale = 2 * math.pi / period
    k = 4 * math.pi * r.frequency_hz / SPEED_OF_LIGHT
    channels, which = np.unique(r.frequency_hz, return_inverse=True)

    def search(s0_values: np.ndarray, h_values: np.ndarray):
        best = (-1.0, 0.0, 0.0, 0.0, np.zeros(channels.size))
        h = h_values[:, None]
        for s0 in s0_values:
            d = np.sqrt((s_m[None, :] - s0) ** 2 + h * h)
            z = np.exp(1j * scale * (r.phase_rad[None, :] - sign * k[None, :] * d))
            sums = np.stack([z[:, which == c].sum(axis=1) for c in range(channels.size)], axis=1)
            coherence = np.abs(sums).sum(axis=1) / s_m.size
            i = int(np.argmax(coherence))
            if coherence[i] > best[0]:
                unit = sums[i] / np.maximum(np.abs(sums[i]), 1e-12)
                resultant = min(max(abs(unit.mean()), 1e-12), 1.0)
                best = (float(coherence[i]), float(h_values[i]), float(s0),
                        math.sqrt(-2 * math.log(resultant)) / scale, np.angle(sums[i]) / scale)
        return best

    # coarse, then fine: half a wavelength of range error already scrambles the phase
    coarse = search(peak + np.arange(-0.15, 0.151, 0.015), np.arange(0.2, 4.0, 0.01))
    fine = search(coarse[2] + np.arange(-0.015, 0.0151, 0.003),
                  coarse[1] + np.arange(-0.01, 0.0101, 0.001))
    return fine[0], fine[1], fine[3], fine[4]


def config_lines(config: dict[str, dict[str, object]]) -> list[str]:
    """The TOML lines the scan suggests."""
    out = []
    for section, values in config.items():
        out.append(f"[{section}]")
        for key, value in values.items():
            out.append(f"{key} = {value!r}".replace("'", '"'))
    return out
