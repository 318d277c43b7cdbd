"""Error sources real reads show: a hop set of the reader's own, coupled tags, a tilt-dependent phase."""

import math

import numpy as np
import pytest

from rlsar.config import Settings, load_settings
from rlsar.errors import ConfigError
from rlsar.records import Move, Scene, SceneTag
from rlsar.sim.scanner import SimScanner

PASS = [Move(0.5, 1.0), Move(2.5, 1.0)]


def _scan(scene, settings, seed=0):
    return SimScanner(scene, settings, rng=np.random.default_rng(seed), start=(0.5, 1.0)).scan(PASS)


def _row(*xs):
    return Scene(tuple(SceneTag(f"E{i}", x, 1.0, 0.5) for i, x in enumerate(xs)))


def _clean(**sim):
    return Settings().replace("sim", distance_noise_m=0.0, phase_noise_rad=0.0, **sim)


def test_the_simulated_reader_hops_over_the_channels_it_is_given():
    s = load_settings("realistic").replace("sim", channels_khz=(920_625.0, 921_125.0, 924_125.0))
    log = _scan(_row(1.5), s)
    assert set(np.unique(log.reads.frequency_hz)) == {920.625e6, 921.125e6, 924.125e6}
    with pytest.raises(ConfigError, match="sim.channels_khz"):
        s.replace("sim", channels_khz=(2_450_000.0,))


def test_a_tilted_view_shifts_the_phase_by_beta_times_one_less_its_cosine():
    beta = -2.0
    flat, tilted = _scan(_row(1.5), _clean()), _scan(_row(1.5), _clean(tag_tilt_phase_rad=beta))
    np.testing.assert_array_equal(flat.reads.t, tilted.reads.t)  # no draw without a spread
    x = np.interp(flat.reads.t, flat.feedback.t, flat.feedback.x)
    cos_view = 1.9 / np.sqrt((x - 1.5) ** 2 + 1.9 ** 2)  # antenna 2.4 m up, tag at 0.5 m
    shift = np.angle(np.exp(1j * (tilted.reads.phase_rad - flat.reads.phase_rad) * 2)) / 2
    expected = np.angle(np.exp(1j * beta * (1 - cos_view) * 2)) / 2  # both modulo π
    np.testing.assert_allclose(shift, expected, atol=1e-9)
    assert np.abs(shift).max() > 0.2  # the pass's ends see the tag 28° off: 2 × (1 − 0.885)


def test_a_near_tag_bends_the_phase_and_a_far_one_does_not():
    def bend(tags, coupling):
        """|phase change| of E0's reads that both scans kept (the same attempts), modulo π."""
        on, off = (_scan(_row(*tags), _clean(tag_coupling=c)) for c in (coupling, 0.0))
        pick_on, pick_off = on.reads.epc == "E0", off.reads.epc == "E0"
        _, i, j = np.intersect1d(on.reads.t[pick_on], off.reads.t[pick_off], return_indices=True)
        assert i.size > 1000
        d = on.reads.phase_rad[pick_on][i] - off.reads.phase_rad[pick_off][j]
        return np.abs(np.angle(np.exp(2j * d))) / 2

    assert np.all(bend((1.5,), 0.4) == 0)  # alone
    assert np.all(bend((1.5, 2.6), 0.4) == 0)  # 1.1 m apart: beyond the 0.5 m reach
    near = bend((1.5, 1.58), 0.4)  # 8 cm apart, about λ/4
    assert 0.05 < np.median(near) < math.pi / 2
    assert np.median(bend((1.5, 1.58), 0.2)) < np.median(near)
    with pytest.raises(ConfigError, match="sim.tag_coupling"):
        Settings().replace("sim", tag_coupling=1.5)


def test_the_error_sources_are_off_by_default_and_then_change_nothing():
    s = load_settings("realistic")
    assert (s.sim.tag_coupling, s.sim.tag_tilt_phase_rad, s.sim.tag_tilt_spread_rad,
            s.sim.channels_khz) == (0.0, 0.0, 0.0, ())


def test_rough_is_realistic_in_a_harsher_room():
    rough, realistic = load_settings("rough"), load_settings("realistic")
    assert rough.sar == realistic.sar and rough.convergence == realistic.convergence
    assert (rough.sim.floor_reflection, rough.sim.tag_coupling, rough.sim.tag_tilt_phase_rad) == (
        0.6, 0.4, -2.0)
