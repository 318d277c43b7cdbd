import json

import numpy as np
import pytest

from rlsar.cli import main
from rlsar.config import load_settings
from rlsar.experiments.episode import run_episode
from rlsar.records import Scene, SceneTag, write_scene
from rlsar.sim.scene import random_scene

FAST = """
extends = "thesis"  # the thesis' DoP bound: two tags stay open after tau_init
[track]
speed_mm_min = 6000
[sim]
read_rate_hz = 2000
"""


@pytest.mark.slow  # every step simulates a scan to each of 20 candidates
def test_lookahead_goes_where_its_model_localizes_and_one_seed_gives_one_episode():
    settings = load_settings("calibrated").replace("sim", read_rate_hz=100.0)
    scene = random_scene(15, rng=np.random.default_rng(301))
    runs = [run_episode(scene, settings, "lookahead", 1, max_steps=3) for _ in range(2)]
    assert runs[0].to_json() == runs[1].to_json()
    first = runs[0].result.events
    before = sum(e.converged for e in first[0].estimates)
    assert before < 15  # τ_init leaves tags open, so the model has something to plan for
    assert sum(e.converged for e in first[-1].estimates) > before
    for event in first[1:]:
        x, y = event.path[-1]
        assert 0.0 <= x <= 3.0 and 0.0 <= y <= 2.0 and event.step_distance_m >= 0.5


@pytest.mark.slow  # an emulated track at ten times real speed
def test_lookahead_flies_a_real_track_session(tmp_path):
    """Unlike the hindsight bound it needs no simulated session: only the estimates and a reader model."""
    (tmp_path / "fast.toml").write_text(FAST)
    write_scene(Scene((SceneTag("A1", 1.2, 0.8, 0.6), SceneTag("B2", 2.0, 1.3, 0.2))),
                tmp_path / "scene.json")
    out = tmp_path / "run.json"
    rc = main(["run", "--track", "emulator?scale=10", "--reader", "sim", "--scene",
               str(tmp_path / "scene.json"), "--config", str(tmp_path / "fast.toml"),
               "--planner", "lookahead", "--max-steps", "1", "--json", str(out), "--no-db"])
    assert rc == 0
    data = json.loads(out.read_text())
    assert data["planner"] == "lookahead" and data["steps"] == 1


def test_the_belief_puts_tags_inside_their_regions_and_adds_scans_across_open_tags():
    from rlsar.planner import PlannerState
    from rlsar.planning.lookahead import MAX_SPREAD_M, LookaheadPlanner
    from rlsar.sar.localizer import TagEstimate

    settings = load_settings("realistic")
    tight = TagEstimate("tight", (1.0, 1.0, 0.5), (0.02, 0.02, 0.02), 0.01, False, 10, 10,
                        region=(0.04, 0.06, 0.2))
    wide = TagEstimate("wide", (2.9, 0.1, 1.5), (1.0, 1.0, 1.0), 0.5, False, 10, 10,
                       region=(float("inf"), 2.0, 3.0))
    planner = LookaheadPlanner(draws=200)
    planner.reset(settings, rng=np.random.default_rng(0))
    scenes = planner.imagined_scenes([tight, wide], settings)
    points = np.array([[(t.x, t.y, t.z) for t in s.tags] for s in scenes])  # (draws, tags, 3)
    assert np.all(np.abs(points[:, 0] - tight.position) <= np.array(tight.region) / 2 + 1e-12)
    assert np.ptp(points[:, 0, 2]) > 0.15  # spread over the height the region leaves open
    spread = np.abs(points[:, 1] - wide.position)
    assert np.all(spread <= MAX_SPREAD_M / 2 + 1e-12)  # an infinite or wide region is capped
    assert np.all((points[:, 1, 0] <= 3.0) & (points[:, 1, 2] <= settings.region.z[1]))  # inside
    state = PlannerState((tight, wide), (0.0, 1.0), 6.0, 0, settings)
    candidates = planner.candidates(state)
    assert (1.0, 1.0) in candidates  # over the tag ...
    assert (1.4, 1.0) in candidates  # ... and across it, on the line from the antenna
    assert all(np.hypot(x, y - 1.0) >= 0.5 for x, y in candidates)
    # the grid less the two points within 0.5 m of (0, 1), and the four tag scans less one: the
    # scan past the wide tag is clipped onto the grid's corner (3, 0)
    assert len(candidates) == len(set(candidates)) == 18 + 4 - 1


@pytest.mark.slow  # two planning steps, each simulating scans to every candidate
def test_a_large_scene_draws_fewer_model_scenes(monkeypatch):
    """Past MODEL_BUDGET modelled tags per step the lookahead draws fewer scenes, never none."""
    from rlsar.planning import lookahead
    from rlsar.session import Session
    from rlsar.sim.scanner import SimScanner

    settings = load_settings("calibrated").replace("sim", read_rate_hz=100.0)
    scene = random_scene(15, rng=np.random.default_rng(301))
    session = Session(SimScanner(scene, settings, rng=np.random.default_rng(1)), settings,
                      targets=scene.epcs)
    session.begin()
    used = []
    for budget in (10**6, 1):
        monkeypatch.setattr(lookahead, "MODEL_BUDGET", budget)
        planner = lookahead.LookaheadPlanner()
        planner.attach(session)
        planner.reset(settings, rng=np.random.default_rng(2))
        planner.next_setpoint(session.state())
        used.append(planner.last_draws)
    assert used == [lookahead.DRAWS, 1]
