"""The region reaches the peak the hologram would have over a reflecting floor."""

import dataclasses
import math

import numpy as np
import pytest

from rlsar.config import load_settings
from rlsar.errors import ConfigError
from rlsar.records import ScanLog
from rlsar.sar.floor_rival import floor_axes, floor_peak
from rlsar.sar.groups import CoherentGroups
from rlsar.sar.hologram import FloorImage, holograms_fast
from rlsar.sar.localizer import Localizer
from tests.synthetic import FCC_CHANNELS_HZ, path_log

LAMBDA = 0.3276
Q = 3.49  # a cos^q antenna of 70° half-power beamwidth


def _bounce_phase(antenna, tag, gamma, wavenumber):
    """arg(h²) of a floor (z = 0) bounce of amplitude ``gamma``, one way h = 1 + Γ g (r0/r') e^{-jkΔ}."""
    r0 = np.linalg.norm(antenna - tag, axis=1)
    rp = np.linalg.norm(antenna - tag * np.array([1.0, 1.0, -1.0]), axis=1)
    gain = (((antenna[:, 2] + tag[2]) / rp) / ((antenna[:, 2] - tag[2]) / r0)) ** (Q / 2)
    h = 1 + gamma * gain * r0 / rp * np.exp(-1j * wavenumber * (rp - r0))
    return np.angle(h * h)


def test_a_floor_reflection_is_a_coefficient_on_a_refined_peak():
    settings = load_settings("realistic")
    for bad in (-0.1, 0.8):
        with pytest.raises(ConfigError, match="sar.region_floor_reflection"):
            settings.replace("sar", region_floor_reflection=bad)
    with pytest.raises(ConfigError, match="needs sar.refine"):
        load_settings("thesis").replace("sar", region_floor_reflection=0.5)


def test_under_the_right_floor_the_peak_is_the_tag_where_the_direct_path_misses_it():
    """Noise-free raster reads with a Γ = 0.35 bounce: the direct-path peak is too high or low."""
    settings = load_settings("realistic")
    tag = np.array([1.23, 0.87, 0.75])
    gx, gy = np.meshgrid(np.linspace(0.3, 2.3, 40), np.linspace(0.0, 1.8, 30))
    antenna = np.column_stack([gx.ravel(), gy.ravel(), np.full(gx.size, 2.4)])
    k = 2 * math.pi / LAMBDA
    r0 = np.linalg.norm(antenna - tag, axis=1)
    phase = 2 * (2 * k * r0 - _bounce_phase(antenna, tag, 0.35, k))  # doubled, as channel mode
    groups = CoherentGroups(antenna, phase, np.full(len(r0), 4 * k), np.array([0, len(r0)]))
    start = tag + np.array([0.01, -0.01, 0.05])  # the estimate the search starts around
    axes = floor_axes(settings, start)
    assert [len(a) for a in axes] == [7, 7, 49]
    parts, keys, weights = [[(groups, 0, len(r0))]], [None], [1.0]
    direct = floor_peak(axes, parts, keys, weights, holograms_fast, 0.0)
    model = FloorImage(0.35, 0.0, 2, Q)
    right = floor_peak(axes, parts, keys, weights, lambda p, g: holograms_fast(p, g, model), 0.0)
    assert abs(direct[2] - tag[2]) > 0.03  # the bounce moves the direct-path peak in height
    assert np.all(np.abs(right - tag) < 0.01)  # under the floor's own model it is the tag


def _bounced_log(truth, gamma):
    """A hopping reader's τ_init whose every read carries a floor bounce of ``gamma``."""
    (epc, p), = truth.items()
    log = path_log(truth, frequency_hz=FCC_CHANNELS_HZ, hop_dwell_s=0.2, distance_noise_m=0.003,
                   rng=np.random.default_rng(1))
    reads, fb = log.reads, log.feedback
    antenna = np.column_stack([np.interp(reads.t, fb.t, fb.x), np.interp(reads.t, fb.t, fb.y),
                               np.full(len(reads), 2.4)])
    k = 2 * math.pi * reads.frequency_hz / 299_792_458.0
    phase = np.mod(reads.phase_rad - _bounce_phase(antenna, np.asarray(p), gamma, k), math.pi)
    return ScanLog(fb, dataclasses.replace(reads, phase_rad=phase))


def test_the_region_reaches_the_peak_over_the_floor_where_the_fitted_spread_misses_the_tag():
    truth = {"A": (0.8, 1.2, 0.3)}
    log = _bounced_log(truth, 0.45)  # a stronger floor than the preset's spread was fitted in
    rival = load_settings("realistic")
    assert rival.sar.region_floor_reflection == 0.5
    plain = rival.replace("sar", region_floor_reflection=0.0)
    (a,), (b,) = Localizer(rival).update(log), Localizer(plain).update(log)
    assert a.position == b.position  # the estimate is the direct path's either way
    error = np.abs(np.subtract(a.position, truth["A"]))
    assert error[2] > 0.15  # the bounce moved the peak in height
    assert b.converged and error[2] > b.region[2] / 2  # the fitted spread alone: done, and wrong
    assert a.region[:2] == b.region[:2] and a.region[2] > b.region[2]
    assert np.all(error <= np.asarray(a.region) / 2)  # it now holds the tag
    assert a.converged  # and is still within eq. 3.13's bounds
