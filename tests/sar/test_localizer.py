import math

import numpy as np
import pytest

from rlsar.config import Settings
from rlsar.records import ScanLog
from rlsar.sar.localizer import Localizer
from tests.synthetic import FCC_CHANNELS_HZ, path_log, stop_and_go_log

ON_NODES = {"A": (1.2, 0.8, 0.6), "B": (2.0, 1.5, 1.0), "C": (0.3, 0.2, 0.0), "D": (2.7, 0.4, 1.4)}
SERPENTINE = [(0.0, 0.0), (3.0, 0.0), (3.0, 0.5), (0.0, 0.5), (0.0, 1.0), (3.0, 1.0),
              (3.0, 1.5), (0.0, 1.5), (0.0, 2.0), (3.0, 2.0)]


def _errors(estimates, truth):
    return {e.epc: np.abs(np.array(e.position) - np.array(truth[e.epc])) for e in estimates}


def test_noise_free_reads_on_tau_init_give_the_grid_node_exactly():
    est = Localizer(Settings()).update(path_log(ON_NODES))
    for e in est:
        np.testing.assert_allclose(e.position, ON_NODES[e.epc], atol=1e-9)
        assert e.used_reads == e.reads > 3000


@pytest.mark.parametrize("seed", [1, 2])
def test_thesis_noise_keeps_xy_error_below_15_cm(seed):
    rng = np.random.default_rng(seed)
    # grid nodes, so that the 0.1 m voxel quantisation does not enter the bound
    truth = {f"T{i}": (0.1 * rng.integers(3, 28), 0.1 * rng.integers(3, 18), 0.2 * rng.integers(0, 9))
             for i in range(6)}
    est = Localizer(Settings()).update(path_log(truth, distance_noise_m=0.015, rng=rng))
    for epc, err in _errors(est, truth).items():
        assert err[0] < 0.15 and err[1] < 0.15, (epc, err)


def _split(log, t_cut):
    from rlsar.records import Feedback

    fb, rd = log.feedback, log.reads
    k = int(np.searchsorted(fb.t, t_cut))
    part = []
    for lo, hi, ra, rb in ((0, k + 1, -np.inf, fb.t[k]), (k, len(fb), fb.t[k], np.inf)):
        sel = (rd.t >= ra) & (rd.t < rb) if rb != np.inf else (rd.t >= ra)
        part.append(ScanLog(Feedback(fb.t[lo:hi], fb.x[lo:hi], fb.y[lo:hi]), rd.take(sel)))
    return part


@pytest.mark.parametrize("combine", ["clusters", "channels"])
def test_scans_split_mid_path_equal_one_scan(combine):
    log = path_log(ON_NODES, distance_noise_m=0.015, frequency_hz=FCC_CHANNELS_HZ[:3])
    # unbinned: the same sums up to the kernel's single precision; binned: a bin ends with its scan
    for bin_wavelengths, tol in ((0.0, 1e-5), (1 / 16, 5e-3)):
        settings = Settings().replace("sar", combine=combine, bin_wavelengths=bin_wavelengths)
        whole = Localizer(settings)
        whole.update(log)
        inc = Localizer(settings)
        for part in _split(log, log.feedback.t[0] + 150.0):
            inc.update(part)
        for epc in ON_NODES:
            peak = whole.hologram(epc).max()
            np.testing.assert_allclose(inc.hologram(epc), whole.hologram(epc), rtol=0,
                                       atol=tol * peak)
            assert inc.antenna_positions(epc).shape == whole.antenna_positions(epc).shape


def test_clusters_below_five_reads_are_dropped():
    log = path_log({"A": (1.2, 0.8, 0.6)}, waypoints=[(0.5, 0.5), (0.5, 0.501)], rate_hz=800.0)
    short = ScanLog(log.feedback, log.reads.take(np.arange(4)))
    (e,) = Localizer(Settings()).update(short)
    assert e.reads == 4 and e.used_reads == 0 and e.position is None


def test_targets_never_read_are_listed_without_position():
    loc = Localizer(Settings(), targets=["A", "ZZ"])
    est = {e.epc: e for e in loc.update(path_log(ON_NODES))}
    assert set(est) == {"A", "ZZ"}
    assert est["ZZ"].position is None and not est["ZZ"].converged
    assert est["ZZ"].to_json()["x"] is None and est["ZZ"].to_json()["dop"] is None


def test_straight_line_scan_gives_infinite_dop_not_a_crash():
    log = path_log({"A": (1.5, 1.0, 0.5)}, waypoints=[(0.5, 1.0), (2.5, 1.0)])
    (e,) = Localizer(Settings()).update(log)
    assert e.dop == math.inf and not e.converged


def test_stop_and_go_localizes_like_a_continuous_scan():
    truth = {"A": (1.2, 0.8, 0.6), "B": (2.3, 1.3, 0.2)}
    rng = np.random.default_rng(5)
    offsets = rng.uniform(0, 2 * np.pi, 4)
    sg = stop_and_go_log(truth, channel_offsets=offsets, distance_noise_m=0.005, rng=rng)
    cont = path_log(truth, distance_noise_m=0.005, rng=rng)
    for combine in ("clusters", "channels"):
        s = Settings().replace("sar", combine=combine)
        err_sg = _errors(Localizer(s).update(sg), truth)
        err_c = _errors(Localizer(s).update(cont), truth)
        for epc in truth:
            assert np.linalg.norm(err_sg[epc]) <= np.linalg.norm(err_c[epc]) + 0.11, combine


def test_channel_mode_localizes_hopping_reads_the_cluster_mode_cannot():
    truth = {"A": (1.2, 0.8, 0.6), "B": (2.1, 1.3, 0.8)}
    rng = np.random.default_rng(7)
    offsets = rng.uniform(0, 2 * np.pi, 50)
    log = path_log(truth, frequency_hz=FCC_CHANNELS_HZ, hop_dwell_s=0.2,
                   channel_offsets=offsets, rate_hz=20.0, distance_noise_m=0.005, rng=rng)
    channels = Localizer(Settings().replace("sar", combine="channels")).update(log)
    for epc, err in _errors(channels, truth).items():
        assert err[0] < 0.15 and err[1] < 0.15, (epc, err)
    # clusters of one dwell span a few millimetres: their holograms are nearly flat
    clusters = Localizer(Settings()).update(log)
    assert all(max(e.interval) > 1.0 for e in clusters)
    # the λ/8 gap filter guards the unwrapping of a cluster; a channel is never unwrapped,
    # so in channel mode the gap setting has no effect at all
    wide = Settings().replace("sar", combine="channels", max_gap_wavelengths=100.0)
    assert Localizer(wide).update(log) == channels


def test_flat_region_and_fine_grid_work():
    s = Settings().replace("region", z=(0.6, 0.6)).replace("grid", dx=0.02, dy=0.02)
    s = s.replace("region", x=(1.0, 1.6), y=(0.5, 1.1))
    (e,) = Localizer(s).update(path_log({"A": (1.2, 0.8, 0.6)}))
    np.testing.assert_allclose(e.position, (1.2, 0.8, 0.6), atol=1e-9)


def test_refinement_finds_an_off_grid_tag_more_closely():
    truth = {"A": (1.23, 0.86, 0.6)}
    log = path_log(truth)
    (coarse,) = Localizer(Settings()).update(log)
    (fine,) = Localizer(Settings().replace("sar", refine=True)).update(log)
    err_c = np.linalg.norm(np.array(coarse.position[:2]) - truth["A"][:2])
    err_f = np.linalg.norm(np.array(fine.position[:2]) - truth["A"][:2])
    assert err_f < 0.015 < err_c


def test_reference_kernel_setting_gives_same_estimates():
    log = path_log({"A": (1.2, 0.8, 0.6)}, waypoints=[(0.5, 0.5), (1.0, 0.5), (1.0, 1.0)])
    fast = Localizer(Settings()).update(log)[0]
    ref = Localizer(Settings().replace("sar", kernel="reference")).update(log)[0]
    assert fast.position == ref.position and fast.interval == ref.interval


def _raster_of_one_channel():
    """A 7-line raster, one channel, noise-free, no multipath: a channel's sum has narrow lobes."""
    from rlsar.config import load_settings
    from rlsar.records import Move
    from rlsar.sim.scanner import SimScanner
    from rlsar.sim.scene import random_scene, settings_for_scene

    scene = random_scene(15, rng=np.random.default_rng([77, 0]))
    settings = settings_for_scene(load_settings("realistic"), scene).replace(
        "sim", hopping=False, multipath=False, phase_noise_rad=0.0, distance_noise_m=0.0)
    moves = []
    for k, y in enumerate(np.linspace(0.1, 1.9, 7)):
        xs = (0.1, 2.9) if k % 2 == 0 else (2.9, 0.1)
        moves += [Move(xs[0], y, 3000, True), Move(xs[1], y, 3000, True)]
    log = SimScanner(scene, settings, rng=np.random.default_rng(0)).scan(moves)
    truth = {t.epc: (t.x, t.y, t.z) for t in scene.tags}
    return settings, log, truth


@pytest.mark.slow  # about 5 s
def test_refining_several_candidates_finds_the_lobe_the_coarse_argmax_misses():
    settings, log, truth = _raster_of_one_channel()
    far = {}
    for k in (1, 4):
        estimates = Localizer(settings.replace("sar", refine_candidates=k), truth).update(log)
        far[k] = sum(np.linalg.norm(err) > 0.1 for err in _errors(estimates, truth).values())
    assert far[1] >= 3 and far[4] <= 1, far  # 0.1 m voxels sample a 3 cm lobe wherever they fall
    # the lobe box: a few centimetres across x and y on a lone lobe, and it holds the tag
    lobes = settings.replace("sar", refine_candidates=4, region_box="lobes")
    estimates = Localizer(lobes, truth).update(log)
    errors = _errors(estimates, truth)
    held = [e for e in estimates if np.all(errors[e.epc] <= np.array(e.region) / 2)]
    assert len(held) >= 13
    assert np.median([e.region[0] for e in estimates]) < 0.15


@pytest.mark.parametrize("combine", ["channels", "coherent"])
def test_a_refinement_past_its_cache_gives_the_same_estimates_and_keeps_less(combine):
    truth = {"A": (1.23, 0.86, 0.6), "B": (2.04, 1.37, 1.0), "C": (0.61, 1.52, 0.2)}
    log = path_log(truth, distance_noise_m=0.015, frequency_hz=FCC_CHANNELS_HZ[:6])
    settings = Settings().replace("sar", refine=True, refine_candidates=4, combine=combine)
    parts = _split(log, log.feedback.t[0] + 150.0)
    kept, summed = Localizer(settings), Localizer(settings.replace("sar", refine_cache_mb=0.0))
    for part in parts:  # the second scan adds reads to the kept sums, or sums them all again
        a, b = kept.update(part), summed.update(part)
        for x, y in zip(a, b, strict=True):
            np.testing.assert_allclose(x.position, y.position, atol=1e-9)
            np.testing.assert_allclose(x.region, y.region, atol=1e-9)
            assert (x.converged, x.combine) == (y.converged, y.combine)
    assert summed.nbytes() < kept.nbytes()  # the cache is the difference: nothing else differs
