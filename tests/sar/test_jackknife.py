"""The region's jackknife: the session's own reads widen it where the fitted spread does not hold."""

import dataclasses
import math

import numpy as np
import pytest

from rlsar.config import load_settings
from rlsar.errors import ConfigError
from rlsar.records import ScanLog
from rlsar.sar.confidence import region_sizes
from rlsar.sar.jackknife import aperture_blocks, t_quantile
from rlsar.sar.localizer import Localizer
from tests.synthetic import FCC_CHANNELS_HZ, path_log


@pytest.mark.parametrize(("coverage", "dof", "table"), [
    (0.95, 1, 12.706), (0.95, 2, 4.303), (0.95, 5, 2.571), (0.99, 7, 3.499), (0.95, 30, 2.042),
])
def test_students_quantile_matches_the_printed_tables(coverage, dof, table):
    assert t_quantile(coverage, dof) == pytest.approx(table, abs=1e-3)


def test_blocks_are_equal_shares_of_the_reads_in_order_along_the_aperture():
    rng = np.random.default_rng(3)
    along = rng.uniform(0.0, 2.0, 600)
    positions = np.column_stack([1.0 + 0.6 * along, 0.5 + 0.8 * along, np.full(600, 2.4)])
    blocks = aperture_blocks(positions, 6)
    assert np.bincount(blocks).tolist() == [100] * 6
    order = np.argsort(along)
    assert np.all(np.diff(blocks[order]) >= 0) or np.all(np.diff(blocks[order]) <= 0)


def test_a_region_needs_blocks_that_can_be_left_out():
    settings = load_settings("realistic")
    for bad in (1, 65, -2, 2.5, True):
        with pytest.raises(ConfigError, match="sar.region_jackknife_blocks"):
            settings.replace("sar", region_jackknife_blocks=bad)
    with pytest.raises(ConfigError, match="needs sar.refine"):
        load_settings("thesis").replace("sar", region_jackknife_blocks=8)


def test_the_region_is_at_least_students_interval_of_the_spread():
    sar = load_settings("realistic").sar
    box = (0.02, 0.02, 0.05)
    assert region_sizes(box, sar, 0.9, (0.0, 0.0, 0.0)) == region_sizes(box, sar, 0.9)
    wide = region_sizes(box, sar, 0.9, (0.0, 0.0, 0.1))
    t = t_quantile(sar.region_level ** (1 / 3), sar.region_jackknife_blocks - 1)
    assert wide[2] == pytest.approx(2 * t * 0.1)
    assert wide[:2] == region_sizes(box, sar, 0.9)[:2]


def _hopping_log(truth, ghost_dz=0.0):
    """A realistic-like session; with ``ghost_dz`` one block of the aperture (the last of 8) hears
    the tag that much higher, as a room's bounce can make it."""
    (epc, p), = truth.items()
    log = path_log(truth, frequency_hz=FCC_CHANNELS_HZ, hop_dwell_s=0.2, distance_noise_m=0.003,
                   rng=np.random.default_rng(1))
    if not ghost_dz:
        return log
    ghost = path_log({epc: (p[0], p[1], p[2] + ghost_dz)}, frequency_hz=FCC_CHANNELS_HZ,
                     hop_dwell_s=0.2, distance_noise_m=0.003, rng=np.random.default_rng(1))
    reads, fb = log.reads, log.feedback
    at = np.column_stack([np.interp(reads.t, fb.t, fb.x), np.interp(reads.t, fb.t, fb.y),
                          np.zeros(len(reads))])
    phase = np.where(aperture_blocks(at, 8) == 7, ghost.reads.phase_rad, reads.phase_rad)
    return ScanLog(fb, dataclasses.replace(reads, phase_rad=phase))


def _both(log):
    jack = load_settings("realistic").replace("sar", region_floor_reflection=0.0)  # the jackknife alone
    assert jack.sar.region_jackknife_blocks == 8
    plain = jack.replace("sar", region_jackknife_blocks=0)
    (a,), (b,) = Localizer(jack).update(log), Localizer(plain).update(log)
    return a, b


def test_clean_reads_leave_the_region_as_the_fitted_spread_makes_it():
    a, b = _both(_hopping_log({"A": (0.8, 1.2, 0.9)}))
    assert a.position == b.position and a.converged and b.converged
    assert a.region == b.region
    assert max(a.spread) < 0.02  # under one step of the jackknife's grid in height
    assert b.spread == (0.0, 0.0, 0.0)


def test_a_block_of_the_aperture_that_hears_the_tag_elsewhere_widens_its_region():
    truth = {"A": (0.8, 1.2, 0.9)}
    a, b = _both(_hopping_log(truth, ghost_dz=0.4))
    assert a.position == b.position  # seven blocks of eight agree: the estimate stays
    assert b.converged  # the fitted spread alone calls it done
    assert max(a.spread) > 0.05  # without the ghost's block the peak moves
    assert all(u >= v for u, v in zip(a.region, b.region, strict=True))
    assert max(u / v for u, v in zip(a.region, b.region, strict=True)) > 2
    assert not a.converged  # too wide for eq. 3.13: the tag stays open for more reads
    error = np.abs(np.subtract(a.position, truth["A"]))
    assert np.all(error <= np.asarray(a.region) / 2)


def test_in_coherent_mode_only_the_tag_whose_block_disagrees_is_widened():
    tags = {"A": (0.8, 1.2, 0.9), "B": (1.6, 0.7, 0.5), "C": (2.2, 1.4, 0.3), "D": (1.2, 0.5, 1.1)}
    offsets = np.random.default_rng(7).uniform(0, 2 * math.pi, len(FCC_CHANNELS_HZ))
    kw = dict(frequency_hz=FCC_CHANNELS_HZ, hop_dwell_s=0.2, distance_noise_m=0.003,
              channel_offsets=offsets)
    log = path_log(tags, rng=np.random.default_rng(1), **kw)
    ghost = path_log({**tags, "A": (0.8, 1.2, 1.3)}, rng=np.random.default_rng(1), **kw)
    reads, fb = log.reads, log.feedback
    at = np.column_stack([np.interp(reads.t, fb.t, fb.x), np.interp(reads.t, fb.t, fb.y),
                          np.zeros(len(reads))])
    is_a = reads.epc == "A"
    block = np.full(len(reads), -1)
    block[is_a] = aperture_blocks(at[is_a], 8)
    phase = np.where(block == 7, ghost.reads.phase_rad, reads.phase_rad)
    bent = ScanLog(fb, dataclasses.replace(reads, phase_rad=phase))
    jack = load_settings("realistic").replace("sar", combine="coherent", region_floor_reflection=0.0)
    plain = jack.replace("sar", region_jackknife_blocks=0)
    a = {e.epc: e for e in Localizer(jack).update(bent)}
    b = {e.epc: e for e in Localizer(plain).update(bent)}
    assert all(e.combine == "coherent" for e in a.values())  # the channels' offsets were fitted
    assert b["A"].converged and not a["A"].converged and max(a["A"].spread) > 0.05
    for epc in "BCD":  # their reads agree: the same region, converged
        assert a[epc].region == b[epc].region and a[epc].converged
