"""Read zones (``[sar] read_range_m``): a tag's hologram covers the track within range of its reads."""

import numpy as np

from rlsar.config import Settings
from rlsar.records import ScanLog
from rlsar.sar.hologram import VoxelGrid
from rlsar.sar.localizer import Localizer
from rlsar.sar.tag_state import read_zone
from tests.synthetic import FCC_CHANNELS_HZ, path_log

LONG = Settings().replace("region", x=(0.0, 10.0)).replace("track", x=(0.0, 10.0)).replace(
    "sar", refine=True, refine_candidates=4, combine="channels")
TAGS = {"A": (1.23, 0.86, 0.6), "B": (8.62, 1.37, 1.0), "C": (5.04, 0.52, 0.2)}
HEARD_WITHIN_M = 3.0  # the synthetic reader's range


def _store_log() -> ScanLog:
    """A serpentine over a 10 x 2 m track; each tag heard only within 3 m, horizontally."""
    log = path_log(TAGS, [(0.3, 0.4), (9.7, 0.4), (9.7, 1.0), (0.3, 1.0), (0.3, 1.6), (9.7, 1.6)],
                   rate_hz=20.0,
                   distance_noise_m=0.01, frequency_hz=FCC_CHANNELS_HZ[:6])
    r, fb = log.reads, log.feedback
    ax, ay = np.interp(r.t, fb.t, fb.x), np.interp(r.t, fb.t, fb.y)
    truth = np.array([TAGS[e][:2] for e in r.epc])
    near = np.hypot(ax - truth[:, 0], ay - truth[:, 1]) <= HEARD_WITHIN_M
    return ScanLog(fb, r.take(near))


def test_a_zone_holds_every_voxel_within_range_of_every_read_and_marks_its_cut_edge():
    grid = VoxelGrid.from_settings(LONG.region, LONG.grid)
    antenna = np.array([[2.0, 0.5, 2.4], [4.5, 1.5, 2.4]])
    zone = read_zone(grid, antenna, 3.0)
    assert np.isclose(zone.grid.xs[0], 1.4) and np.isclose(zone.grid.xs[-1], 5.1)  # 1.5–5.0 and a voxel
    assert zone.grid.ys.shape == grid.ys.shape  # 2 m wide: y is never cut
    edge = zone.edge.reshape(zone.grid.shape)
    assert edge[0].all() and edge[-1].all() and not edge[1:-1].any()
    whole = read_zone(grid, antenna, np.inf)
    assert whole.grid is grid and whole.edge is None
    apart = np.array([[0.5, 1.0, 2.4], [9.5, 1.0, 2.4]])  # farther apart than twice the range
    assert read_zone(grid, apart, 3.0).grid.shape == grid.shape


def test_zones_give_the_whole_grids_estimates_in_a_fraction_of_the_memory():
    log = _store_log()
    lean = LONG.replace("sar", refine_cache_mb=0.0)  # the voxel-sized state alone, and the reads
    whole, zoned = Localizer(lean), Localizer(lean.replace("sar", read_range_m=3.5))
    a, b = whole.update(log), zoned.update(log)
    for x, y in zip(a, b, strict=True):
        assert np.linalg.norm(np.subtract(x.position, TAGS[x.epc])) < 0.15  # z resolves worst
        np.testing.assert_allclose(x.position, y.position, atol=1e-9)
        np.testing.assert_allclose(x.region, y.region, atol=1e-9)
        assert x.converged == y.converged
    assert zoned.nbytes() < 0.7 * whole.nbytes()  # the rest is the reads both keep
    for epc in TAGS:  # heard over about 6 m of the 10: a zone of about 3.3 m
        assert zoned._tags[epc].hologram.size < 0.4 * whole._tags[epc].hologram.size
    for epc in TAGS:  # the map's hologram is the whole grid's, zero outside the zone
        h = zoned.hologram(epc)
        assert h.shape == whole.hologram(epc).shape
        assert np.unravel_index(np.argmax(h), h.shape) == np.unravel_index(
            np.argmax(whole.hologram(epc)), h.shape)


def test_a_range_too_short_for_the_reader_cannot_place_the_tag_where_it_is():
    log = _store_log()
    (a, *_), (b, *_) = Localizer(LONG).update(log), \
        Localizer(LONG.replace("sar", read_range_m=1.0)).update(log)
    # heard from up to 3 m away, "1 m" leaves no voxel near every read: x is kept whole then
    assert np.linalg.norm(np.subtract(b.position, TAGS["A"])) < 0.15
    np.testing.assert_allclose(a.position, b.position, atol=1e-9)
