"""The simulated track and reader behind the Scanner interface (thesis §4.2).

:class:`SimScanner` takes the same trajectories as the hardware and returns
the same :class:`~rlsar.records.ScanLog`, so the localizer cannot tell the
two apart. Read attempts arrive as a Poisson process at the reader's total
rate, shared evenly by the scene's tags (anti-collision rounds); each attempt
succeeds with the readability t_r of eq. 4.1 of its simulated RSSI.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Iterable, Sequence

import numpy as np

from rlsar.config import SPEED_OF_LIGHT, Settings
from rlsar.paths import tau_init
from rlsar.records import Move, Reads, ScanLog, Scene
from rlsar.sim.motion import plan_motion, sample_feedback, sample_read_times
from rlsar.sim.radio import FCC_CHANNELS_HZ, RadioModel, readability
from rlsar.sim.scene import check_scene_in_region, furniture_surfaces, settings_for_scene

SIM_EPOCH_S = 1_767_225_600.0  # [s] 2026-01-01T00:00:00Z, the simulated clock's start
PAUSE_BETWEEN_SCANS_S = 0.5  # [s] planner and link time between two scans
COUPLING_RANGE_M = 0.5  # [m] tags farther apart than this do not couple (sim.tag_coupling)
COINCIDENT_M = 0.01  # [m] tags closer than this are one spot (a survey listing two tags there)


class SimScanner:
    """A simulated track and reader over a scene.

    Args:
        scene: the tags (true positions, LoS flags) and furniture.
        settings: run settings; the scene's track and region take precedence.
        rng: the only source of randomness; one seed gives one log, bit for bit.
        start: initial antenna position [m]; defaults to the first corner of τ_init.
    """

    def __init__(
        self,
        scene: Scene,
        settings: Settings,
        *,
        rng: np.random.Generator,
        start: tuple[float, float] | None = None,
    ) -> None:
        self.settings = settings_for_scene(settings, scene)
        check_scene_in_region(scene, self.settings)
        self.scene = scene
        self.rng = rng
        self.radio = RadioModel(self.settings.sim, furniture_surfaces(scene))
        self._tags = scene.positions()
        self._los = np.array([t.los for t in scene.tags], dtype=bool)
        self._epcs = np.array(scene.epcs, dtype=str)
        n = len(scene.tags)
        self._unreported = np.zeros(n, dtype=bool)
        self._tag_offset = rng.uniform(0.0, 2.0 * math.pi, n)  # tag and cable phase θ
        sim = self.settings.sim
        self._tilt = np.full(n, sim.tag_tilt_phase_rad)  # β of each tag; drawn only with a spread
        if sim.tag_tilt_spread_rad:
            self._tilt = rng.normal(sim.tag_tilt_phase_rad, sim.tag_tilt_spread_rad, n)
        self._neighbours = _neighbours(self._tags, COUPLING_RANGE_M if sim.tag_coupling else 0.0)
        self._channels_hz = (np.asarray(sim.channels_khz, dtype=np.float64) * 1e3
                             if sim.channels_khz else FCC_CHANNELS_HZ)
        self._channel_offset = rng.uniform(0.0, 2.0 * math.pi, self._channels_hz.size)
        self._hop_order = rng.permutation(self._channels_hz.size)
        track = self.settings.track
        if start is None:
            first = tau_init(track)[0]
            start = (first.x, first.y)
        track.require(*start, "start position")
        self._position = (float(start[0]), float(start[1]))
        self._clock = SIM_EPOCH_S
        self._hopping = sim.hopping

    @property
    def position(self) -> tuple[float, float]:
        """Current antenna (x, y) [m]."""
        return self._position

    def scan(self, trajectory: Sequence[Move]) -> ScanLog:
        """Fly the trajectory from the current position and return what was recorded.

        Raises:
            TrackError: a setpoint lies outside the track (nothing moves).
        """
        s = self.settings
        motion = plan_motion(self._position, trajectory, s.track, self._clock)
        feedback = sample_feedback(motion, s.sim.feedback_hz, s.sim.feedback_jitter_s, self.rng)
        t = sample_read_times(motion, self._attempt_rate_hz(), self.rng)
        reads = self._reads_at(t, motion.position(t))
        end = motion.xy[-1]
        self._position = (float(end[0]), float(end[1]))
        self._clock = motion.end_time + PAUSE_BETWEEN_SCANS_S
        return ScanLog(feedback, reads)

    def fork(self, rng: np.random.Generator | None = None) -> SimScanner:
        """An independent copy at the same position and clock, drawing from ``rng``.

        Without ``rng`` the copy continues this scanner's random stream (a copy
        of its state), so both record the same reads from here on.
        """
        twin = copy.copy(self)
        twin.rng = copy.deepcopy(self.rng) if rng is None else rng
        twin._unreported = self._unreported.copy()
        return twin

    def stop_reporting(self, epcs: Iterable[str]) -> None:
        """Report no more reads of these tags (the training env's localized ones).

        They still take their share of the read attempts, as in the field; only
        the reads a caller would discard are not simulated: the attempts on the
        others are a Poisson process at their share of the rate. Which reads the
        other tags get is unchanged in distribution, not in the random draws.
        """
        index = {epc: i for i, epc in enumerate(self.scene.epcs)}
        for epc in epcs:
            self._unreported[index[epc]] = True

    def reads_on_path(self, t_knots: np.ndarray, xy_knots: np.ndarray) -> Reads:
        """Reads along a piecewise-linear path given by knot times [s] and positions [m].

        The hardware-in-the-loop reader uses this with the real track's
        feedback rows as knots.
        """
        t_knots = np.asarray(t_knots, dtype=np.float64)
        xy_knots = np.asarray(xy_knots, dtype=np.float64)
        if t_knots.size < 2 or t_knots[-1] <= t_knots[0]:
            return Reads.empty()
        duration = float(t_knots[-1] - t_knots[0])
        n = self.rng.poisson(self._attempt_rate_hz() * duration)
        t = np.sort(self.rng.uniform(t_knots[0], t_knots[-1], n))
        xy = np.column_stack([np.interp(t, t_knots, xy_knots[:, 0]),
                              np.interp(t, t_knots, xy_knots[:, 1])])
        return self._reads_at(t, xy)

    def _attempt_rate_hz(self) -> float:
        """Read attempts per second on the tags still reported: each tag gets 1/n of the rate."""
        n_tags = self._tags.shape[0]
        reported = n_tags - int(self._unreported.sum())
        return self.settings.sim.read_rate_hz * reported / n_tags if n_tags else 0.0

    def _reads_at(self, t: np.ndarray, xy: np.ndarray) -> Reads:
        """Read attempts at times ``t`` from antenna positions ``xy``, each for a reported tag.

        The attempts on unreported tags were thinned out of the Poisson process.
        """
        reported = np.flatnonzero(~self._unreported)
        if reported.size == 0:
            t, xy, tag = t[:0], xy[:0], np.zeros(0, dtype=np.int64)
        else:
            tag = reported[self.rng.integers(0, reported.size, t.size)]
        return self._reads(t, tag, xy)

    def _frequencies(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        if not self._hopping:
            return np.full(t.size, self.settings.radio.frequency_hz), np.zeros(t.size)
        slot = np.floor((t - SIM_EPOCH_S) / self.settings.sim.dwell_s).astype(np.int64)
        channel = self._hop_order[slot % self._channels_hz.size]
        return self._channels_hz[channel], self._channel_offset[channel]

    def _reads(self, t: np.ndarray, tag: np.ndarray, xy: np.ndarray) -> Reads:
        sim = self.settings.sim
        rng = self.rng
        n = t.size
        antenna = np.column_stack([xy, np.full(n, self.settings.track.antenna_z)])
        tag_xyz = self._tags[tag]
        diff = antenna - tag_xyz
        r_true = np.sqrt(np.einsum("ij,ij->i", diff, diff))
        r = r_true + rng.uniform(-sim.distance_noise_m, sim.distance_noise_m, n)  # n_r, §4.2
        freq, channel_offset = self._frequencies(t)
        wavelength = SPEED_OF_LIGHT / freq
        k = (2.0 * math.pi) / wavelength
        rssi = self.radio.direct_rssi_dbm(r, diff[:, 2] / r_true, self._los[tag], wavelength)
        rssi += rng.normal(0.0, sim.rssi_noise_db, n)
        channel = None
        if sim.multipath:
            channel = self.radio.multipath(antenna, tag_xyz, r, k)
        if sim.tag_coupling:
            one_way = 1.0 + self.radio.coupling(antenna, tag_xyz, self._neighbours[tag], r, k)
            channel = one_way * one_way * (1.0 if channel is None else channel)
        if channel is not None:
            rssi += 20.0 * np.log10(np.maximum(np.abs(channel), 1e-6))
        kept = rng.random(n) < readability(rssi)  # t_r, eq. 4.1
        tag, r, k, freq = tag[kept], r[kept], k[kept], freq[kept]
        phase = 2.0 * k * r + self._tag_offset[tag] + rng.normal(0.0, sim.phase_noise_rad, r.size)
        if sim.tag_tilt_phase_rad or sim.tag_tilt_spread_rad:
            phase += self._tilt[tag] * (1.0 - (diff[:, 2] / r_true)[kept])  # β (1 − cos θ)
        if self._hopping:
            phase += channel_offset[kept]
        if channel is not None:
            phase -= np.angle(channel[kept])
        phase = np.mod(phase, self.settings.radio.phase_period_rad)
        return Reads.from_columns(t[kept], self._epcs[tag], np.round(rssi[kept], 1), phase, freq)


def _neighbours(tags: np.ndarray, within_m: float) -> np.ndarray:
    """Per tag, the positions of the other tags within ``within_m``, shape (m, K, 3), NaN-padded."""
    if within_m <= 0 or tags.shape[0] < 2:
        return np.full((tags.shape[0], 0, 3), np.nan)
    apart = np.linalg.norm(tags[:, None, :] - tags[None, :, :], axis=2)
    near = (apart <= within_m) & (apart > COINCIDENT_M)  # two tags on one spot: no coupling
    out = np.full((tags.shape[0], max(1, int(near.sum(axis=1).max())), 3), np.nan)
    for i in range(tags.shape[0]):
        j = np.flatnonzero(near[i])
        out[i, :j.size] = tags[j]
    return out
