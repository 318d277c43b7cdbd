import math

import numpy as np
import pytest

from rlsar.config import SPEED_OF_LIGHT, Settings, load_settings
from rlsar.errors import TrackError
from rlsar.paths import tau_init
from rlsar.records import Move, read_scene, write_scene
from rlsar.sar.localizer import Localizer
from rlsar.sim.motion import plan_motion, sample_feedback
from rlsar.sim.radio import FCC_CHANNELS_HZ, readability
from rlsar.sim.scanner import SimScanner
from rlsar.sim.scene import random_scene, store_scene

SERPENTINE = [Move(x, y) for x, y in [(0.1, 0.1), (2.9, 0.1), (2.9, 0.7), (0.1, 0.7), (0.1, 1.3),
                                     (2.9, 1.3), (2.9, 1.9), (0.1, 1.9)]]


def test_readability_follows_eq_4_1():
    rssi = np.array([-90.0, -80.0, -64.0, -56.0, -48.0, -40.0])
    np.testing.assert_allclose(readability(rssi), [0.0, 0.0, 0.5, 0.75, 1.0, 1.0])


def test_motion_timing_and_feedback():
    track = Settings().track
    motion = plan_motion((0.5, 0.5), tau_init(track), track, t0=100.0)
    assert motion.length_m == pytest.approx(6.0)
    assert motion.end_time - 100.0 == pytest.approx(360.0)  # 6 m at 1000 mm/min
    fb = sample_feedback(motion, 10.0, 0.002, np.random.default_rng(0))
    assert fb.t[0] == 100.0 and fb.t[-1] == pytest.approx(460.0)
    assert np.all(np.diff(fb.t) > 0) and abs(len(fb) - 3601) <= 2
    np.testing.assert_allclose(np.diff(fb.t)[1:-1].mean(), 0.1, atol=1e-3)


def test_setpoint_outside_bounds_is_refused_not_clamped():
    scanner = SimScanner(store_scene(), Settings(), rng=np.random.default_rng(0))
    with pytest.raises(TrackError, match=r"move 2 \(3.5000, 1.0000\) m is outside the track"):
        scanner.scan([Move(1.0, 1.0), Move(3.5, 1.0)])
    assert scanner.position == (0.5, 0.5)  # nothing moved


def test_reads_only_where_the_read_flag_is_set():
    scanner = SimScanner(store_scene(), Settings(), rng=np.random.default_rng(0))
    log = scanner.scan([Move(2.5, 0.5, 1000, False), Move(2.5, 1.5, 1000, True)])
    t_switch = log.feedback.t[0] + 2.0 / (1000 / 60000)
    assert len(log.reads) > 1000 and log.reads.t.min() >= t_switch


def test_phases_match_distances_modulo_pi_within_the_noise():
    scene = store_scene()
    settings = Settings()
    scanner = SimScanner(scene, settings, rng=np.random.default_rng(3))
    log = scanner.scan([Move(0.5, 1.5), Move(2.5, 1.5)])
    epc = scene.tags[4].epc
    sel = log.reads.epc == epc
    t = log.reads.t[sel]
    x = np.interp(t, log.feedback.t, log.feedback.x)
    y = np.interp(t, log.feedback.t, log.feedback.y)
    tag = scene.tags[4]
    r = np.sqrt((x - tag.x) ** 2 + (y - tag.y) ** 2 + (2.4 - tag.z) ** 2)
    lam = SPEED_OF_LIGHT / 915e6
    residual = log.reads.phase_rad[sel] - 4 * math.pi * r / lam
    # remove the tag's constant offset, then wrap into (-pi/2, pi/2]
    residual = np.mod(residual - np.median(np.mod(residual, math.pi)) + math.pi / 2, math.pi)
    residual -= math.pi / 2
    bound = 4 * math.pi * 0.015 / lam + 5 * 0.087  # n_r on distance plus 5 sigma reader noise
    assert np.all(np.abs(residual) < bound) and np.all(log.reads.phase_rad < math.pi)


def test_same_seed_same_log_bit_for_bit():
    def run(seed):
        s = Settings().replace("sim", preset="realistic", hopping=True, multipath=True)
        return SimScanner(store_scene(), s, rng=np.random.default_rng(seed)).scan(tau_init(s.track))

    a, b, c = run(7), run(7), run(8)
    for col in ("t", "rssi_dbm", "phase_rad", "frequency_hz"):
        np.testing.assert_array_equal(getattr(a.reads, col), getattr(b.reads, col))
    np.testing.assert_array_equal(a.feedback.t, b.feedback.t)
    assert len(a.reads) != len(c.reads) or not np.array_equal(a.reads.t, c.reads.t)


def test_realistic_preset_hops_over_the_fcc_channels(tmp_path):
    p = tmp_path / "c.toml"
    p.write_text('[sim]\npreset = "realistic"\n')
    s = load_settings(p)
    assert s.sim.hopping and s.sim.multipath
    log = SimScanner(store_scene(), s, rng=np.random.default_rng(0)).scan(tau_init(s.track))
    assert set(np.unique(log.reads.frequency_hz)) == set(FCC_CHANNELS_HZ)


def test_hidden_tags_are_read_less_than_visible_ones():
    scene = store_scene()
    log = SimScanner(scene, Settings(), rng=np.random.default_rng(0)).scan(tau_init(Settings().track))
    counts = {t.epc: int((log.reads.epc == t.epc).sum()) for t in scene.tags}
    los = np.mean([counts[t.epc] for t in scene.tags if t.los])
    nlos = np.mean([counts[t.epc] for t in scene.tags if not t.los])
    assert nlos < 0.6 * los


def test_store_scene_matches_table_4_1_and_round_trips(tmp_path):
    scene = store_scene()
    assert len(scene.tags) == 15 and sum(t.los for t in scene.tags) == 11
    write_scene(scene, tmp_path / "scene.json")
    assert read_scene(tmp_path / "scene.json") == scene


def test_random_scene_is_seeded():
    a = random_scene(20, rng=np.random.default_rng(4), hidden_share=0.25, track_x=4.0)
    b = random_scene(20, rng=np.random.default_rng(4), hidden_share=0.25, track_x=4.0)
    assert a == b and len(a.tags) == 20 and sum(not t.los for t in a.tags) == 5
    assert all(0 <= t.x <= 4.0 and 0 <= t.y <= 2.0 and 0 <= t.z <= 1.6 for t in a.tags)
    assert random_scene(20, rng=np.random.default_rng(5)) != a


def test_line_of_sight_tags_within_25_cm_after_tau_init_and_a_serpentine():
    scene = store_scene()
    settings = Settings()
    scanner = SimScanner(scene, settings, rng=np.random.default_rng(11))
    loc = Localizer(scanner.settings, scene.epcs)
    loc.update(scanner.scan(tau_init(settings.track)))
    est = {e.epc: e for e in loc.update(scanner.scan(SERPENTINE))}
    for t in scene.tags:
        if t.los:
            err = np.linalg.norm(np.subtract(est[t.epc].position, (t.x, t.y, t.z)))
            assert err < 0.25, (t.epc, err)


def test_unreported_tags_keep_their_share_of_read_attempts():
    from rlsar.sim.scanner import SimScanner
    from rlsar.sim.scene import store_scene

    scene = store_scene()
    counts = []
    for hide in ((), scene.epcs[:10]):
        sim = SimScanner(scene, Settings(), rng=np.random.default_rng(2))
        sim.stop_reporting(hide)
        reads = sim.scan(tau_init(sim.settings.track)).reads
        counts.append({e: int((reads.epc == e).sum()) for e in scene.epcs})
    full, part = counts
    assert all(part[e] == 0 for e in scene.epcs[:10])
    for e in scene.epcs[10:]:  # the same share of the reader's time: about the same reads
        assert abs(part[e] - full[e]) <= 4 * np.sqrt(full[e]) + 5, e
