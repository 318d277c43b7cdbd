"""A session's localization fanned out over worker processes: the same estimates as one process."""

import json

import numpy as np
import pytest

from rlsar.config import load_settings
from rlsar.errors import RlsarError
from rlsar.experiments.episode import run_episode
from rlsar.fanout import FannedLocalizer
from rlsar.records import ScanLog
from rlsar.sar.localizer import Localizer
from rlsar.sim.scene import evaluation_scenes
from tests.synthetic import FCC_CHANNELS_HZ, path_log

REALISTIC = load_settings("realistic")


def test_a_session_over_three_workers_gives_one_processes_episode_to_the_bit():
    scene = evaluation_scenes(1, 3, 24, track_x=6.0, track_y=2.0)[0]
    one = run_episode(scene, REALISTIC, "greedy", 5, max_steps=3, keep_events=False)
    three = run_episode(scene, REALISTIC, "greedy", 5, max_steps=3, keep_events=False, fan_out=3)
    assert one.result.distance_m == three.result.distance_m and one.result.steps == three.result.steps
    assert [repr(e) for e in one.result.estimates] == [repr(e) for e in three.result.estimates]
    assert sum(e.converged for e in one.result.estimates) > 0  # frozen tags went through it too


def test_every_epc_seen_becomes_a_target_in_one_localizers_order():
    tags = {f"T{i}": (0.4 + 0.5 * i, 0.3 + 0.25 * i, 0.2 * (i % 4)) for i in range(5)}
    log = path_log(tags, distance_noise_m=0.01, frequency_hz=FCC_CHANNELS_HZ[:4])
    half = log.feedback.t[len(log.feedback) // 2]
    early = ScanLog(log.feedback, log.reads.take(log.reads.t < half))
    late = ScanLog(log.feedback, log.reads.take(log.reads.t >= half))
    settings = REALISTIC.replace("sar", min_cluster_reads=3)
    single = Localizer(settings)
    with FannedLocalizer(settings, None, 2) as fanned:
        for part in (early, late):
            a, b = single.update(part), fanned.update(part)
            assert [repr(e) for e in a] == [repr(e) for e in b]
        assert fanned.unplaced_reads == single.unplaced_reads
        np.testing.assert_array_equal(fanned.hologram("T3"), single.hologram("T3"))
        np.testing.assert_array_equal(fanned.antenna_positions("T1"), single.antenna_positions("T1"))
        assert fanned.nbytes() == pytest.approx(single.nbytes(), rel=0.01)


def test_what_couples_tags_is_refused_in_one_line():
    coherent = REALISTIC.replace("sar", combine="coherent")
    with pytest.raises(RlsarError, match="coherent.*channel offsets on every tag"):
        FannedLocalizer(coherent, ["A"], 2)
    with FannedLocalizer(REALISTIC, ["A", "B"], 2) as fanned, \
            pytest.raises(RlsarError, match="what-ifs.*without --fan-out"):
        fanned.fork()


def test_a_run_on_the_rig_fanned_out_localizes_its_tags(tmp_path):
    """On the (real-time) emulator the reads differ run to run, and under load so does the
    error after one step: the check is that the fanned-out session runs and places every tag."""
    from rlsar.cli import main
    from rlsar.records import Scene, SceneTag, write_scene

    (tmp_path / "fast.toml").write_text('extends = "calibrated"\n[track]\nspeed_mm_min = 6000\n')
    write_scene(Scene((SceneTag("A1", 1.2, 0.8, 0.6), SceneTag("B2", 2.0, 1.3, 0.2),
                       SceneTag("C3", 0.6, 1.6, 1.0))), tmp_path / "scene.json")
    assert main(["run", "--track", "emulator?scale=10", "--reader", "sim", "--scene",
                 str(tmp_path / "scene.json"), "--config", str(tmp_path / "fast.toml"),
                 "--planner", "greedy", "--max-steps", "1", "--no-db", "--quiet",
                 "--fan-out", "2", "--json", str(tmp_path / "two.json")]) == 0
    two = json.loads((tmp_path / "two.json").read_text())
    assert [t["epc"] for t in two["tags"]] == ["A1", "B2", "C3"] and two["steps"] == 1
    assert all(t["reads"] > 0 and t["x"] is not None for t in two["tags"])  # each localized
