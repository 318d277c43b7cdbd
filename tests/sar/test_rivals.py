"""Rival lobes: on a line aperture the region holds every lobe of P_m at least half the peak."""

import dataclasses

import numpy as np
import pytest

from rlsar.config import GridConfig, RegionConfig, load_settings
from rlsar.errors import ConfigError
from rlsar.records import ScanLog
from rlsar.sar.confidence import lobe_centroid, on_a_line, rival_lobes, rival_reach
from rlsar.sar.hologram import VoxelGrid
from rlsar.sar.localizer import Localizer
from tests.synthetic import FCC_CHANNELS_HZ, path_log

# the AdaRF geometry: a 1 m rail along x, 1 m above the plane of the tags
LINE_LAYER = """extends = "realistic"
[track]
x = [0.0, 1.0]
y = [0.0, 0.01]
antenna_z = 1.0
[region]
x = [0.0, 1.0]
y = [0.0, 0.01]
z = [0.0, 0.65]
[grid]
dx = 0.02
dy = 0.01
dz = 0.02
"""
RAIL = [(0.0, 0.0), (1.0, 0.0)]
READS = dict(frequency_hz=FCC_CHANNELS_HZ, hop_dwell_s=0.2, distance_noise_m=0.003,
             antenna_z=1.0, rate_hz=100, speed_mm_min=300)


def test_a_rail_is_a_line_and_a_rectangle_is_not():
    x = np.linspace(0.0, 3.0, 200)
    wobble = 0.004 * np.sin(40 * x)  # a rail a few millimetres off straight
    rail = np.column_stack([x, 1.0 + wobble, np.full(200, 2.4)])
    assert on_a_line(rail, 0.08)
    corners = np.array([(0.5, 0.5), (0.5, 1.5), (2.5, 1.5), (2.5, 0.5), (0.5, 0.5)])  # tau_init
    sides = [np.linspace(a, b, 50) for a, b in zip(corners[:-1], corners[1:], strict=True)]
    rectangle = np.column_stack([np.vstack(sides), np.full(200, 2.4)])
    assert not on_a_line(rectangle, 0.08)
    assert not on_a_line(rectangle[:100], 0.08)  # two sides: an L is not a line either


def test_rivals_are_the_local_maxima_above_the_ratio_away_from_the_estimate():
    grid = VoxelGrid.from_settings(RegionConfig(x=(0.0, 1.0), y=(0.0, 0.0), z=(0.0, 0.6)),
                                   GridConfig(dx=0.1, dy=0.1, dz=0.1))
    cube = np.full(grid.shape, 0.1)
    cube[5, 0, 3] = 1.0   # the peak
    cube[5, 0, 4] = 0.9   # its own lobe's shoulder: not a maximum
    cube[1, 0, 1] = 0.6   # a rival at (0.1, 0, 0.1)
    cube[9, 0, 5] = 0.4   # a lobe under half the peak
    estimate = np.array([0.52, 0.0, 0.31])
    rivals, heights = rival_lobes(cube.ravel(), grid, 0.5, estimate)
    assert rivals.tolist() == [[0.1, 0.0, 0.1]] and heights == pytest.approx([0.6])
    assert rival_reach(rivals, estimate) == pytest.approx((0.42, 0.0, 0.21))
    assert rival_lobes(cube.ravel(), grid, 0.3, estimate)[0].shape == (2, 3)
    edge = np.zeros(grid.shape, dtype=bool)
    edge[1, 0, 1] = True  # the read zone's cut edge is never a lobe
    assert rival_lobes(cube.ravel(), grid, 0.5, estimate, edge.ravel())[0].shape == (0, 3)
    assert rival_reach(np.zeros((0, 3)), estimate) == (0.0, 0.0, 0.0)


def test_the_centroid_weighs_each_lobe_by_its_height_to_the_power():
    peak, rival = np.array([0.5, 0.0, 0.3]), np.array([[0.1, 0.0, 0.1]])
    # weights 1 and 0.5^2 = 0.25: a fifth of the way to the rival
    assert lobe_centroid(peak, rival, np.array([0.5]), 2.0) == pytest.approx([0.42, 0.0, 0.26])
    assert lobe_centroid(peak, rival, np.array([1.0]), 4.0) == pytest.approx([0.3, 0.0, 0.2])
    assert lobe_centroid(peak, np.zeros((0, 3)), np.zeros(0), 4.0) == pytest.approx(peak)


def test_the_ratio_is_a_fraction_of_the_peak_and_the_power_needs_it():
    settings = load_settings("realistic")
    assert settings.sar.region_rival_ratio == 0.5 and settings.sar.rival_centroid_power == 4
    for bad in (-0.1, 1.0, 2.0):
        with pytest.raises(ConfigError, match="sar.region_rival_ratio"):
            settings.replace("sar", region_rival_ratio=bad)
    with pytest.raises(ConfigError, match="sar.rival_centroid_power"):
        settings.replace("sar", rival_centroid_power=-1.0)
    with pytest.raises(ConfigError, match="needs sar.region_rival_ratio"):
        settings.replace("sar", region_rival_ratio=0.0)


def _rail_session(truth, ghost=None):
    """A tag heard along the rail; with ``ghost``, the last 40 % of the rail hears it there instead,
    as a room's bounce can make one stretch of a pass do."""
    log = path_log({"A": truth}, RAIL, rng=np.random.default_rng(1), **READS)
    if ghost is None:
        return log
    bounce = path_log({"A": ghost}, RAIL, rng=np.random.default_rng(1), **READS)
    x = np.interp(log.reads.t, log.feedback.t, log.feedback.x)
    phase = np.where(x > 0.6, bounce.reads.phase_rad, log.reads.phase_rad)
    return ScanLog(log.feedback, dataclasses.replace(log.reads, phase_rad=phase))


def _with_and_without(tmp_path, log):
    layer = tmp_path / "rail.toml"
    layer.write_text(LINE_LAYER)
    settings = load_settings(layer)
    plain = settings.replace("sar", region_rival_ratio=0.0, rival_centroid_power=0.0)
    (a,), (b,) = Localizer(settings).update(log), Localizer(plain).update(log)
    return a, b


def test_on_a_rail_a_second_lobe_that_holds_the_tag_is_inside_the_region(tmp_path):
    truth = (0.5, 0.0, 0.3)
    a, b = _with_and_without(tmp_path, _rail_session(truth, ghost=(0.45, 0.0, 0.0)))
    error, peak_error = (np.abs(np.subtract(e.position, truth)) for e in (a, b))
    assert np.any(peak_error > np.asarray(b.region) / 2)  # the peak's own box misses the tag
    assert np.all(error <= np.asarray(a.region) / 2)
    assert np.linalg.norm(error) < np.linalg.norm(peak_error)  # the centroid is nearer the tag
    assert not a.converged and not b.converged  # a line never meets eq. 3.11's DoP


def test_a_track_with_two_axes_keeps_its_region(tmp_path):
    log = path_log({"A": (0.8, 1.2, 0.9)}, frequency_hz=FCC_CHANNELS_HZ, hop_dwell_s=0.2,
                   distance_noise_m=0.003, rng=np.random.default_rng(1))
    settings = load_settings("realistic")
    plain = settings.replace("sar", region_rival_ratio=0.0, rival_centroid_power=0.0)
    (a,), (b,) = Localizer(settings).update(log), Localizer(plain).update(log)
    assert a.position == b.position and a.region == b.region and a.converged
