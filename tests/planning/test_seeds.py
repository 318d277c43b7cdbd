import json
from pathlib import Path

import numpy as np
import pytest

from rlsar.cli import main
from rlsar.config import load_settings
from rlsar.experiments.results import paired_difference
from rlsar.experiments.selection import (
    HELD_OUT_SEED,
    SeedFigures,
    held_out_scenes,
    held_out_tag_counts,
    pick,
)
from rlsar.sim.scene import evaluation_scenes

SMALL_WORLDS = Path(__file__).resolve().parents[1] / "small_worlds.toml"  # cheap training worlds
THESIS_WORLD = Path(__file__).resolve().parents[2] / "configs" / "thesis_world.toml"


def test_the_pick_is_the_least_distance_among_seeds_that_converge_every_tag():
    figures = [SeedFigures(0, 9.0, 1.0, 0.02, 15), SeedFigures(1, 7.0, 0.9, 0.02, 14),
               SeedFigures(2, 8.0, 0.96, 0.03, 15)]
    assert pick(figures).seed == 2  # seed 1 flies less but misses tags in 10 % of rounds
    assert pick([SeedFigures(0, 9.0, 0.5, 0.02, 9), SeedFigures(1, 7.0, 0.4, 0.02, 8)]).seed == 0
    # no round converges every tag (the realistic preset): the most tags, not the shortest flight
    assert pick([SeedFigures(0, 35.0, 0.0, 0.05, 7.2), SeedFigures(1, 30.0, 0.0, 0.05, 6.0)]).seed == 0



def _two_worlds(seed, calibrated_m, realistic_m, realistic_tags):
    """A seed's figures in both presets; calibrated rounds all converge, realistic none."""
    worlds = {"calibrated": {"mean_distance_m": calibrated_m, "all_converged_share": 1.0,
                             "mean_error_m": 0.02, "converged_tags_mean": 15.0},
              "realistic": {"mean_distance_m": realistic_m, "all_converged_share": 0.0,
                            "mean_error_m": 0.06, "converged_tags_mean": float(np.mean(realistic_tags))}}
    return SeedFigures(seed, (calibrated_m + realistic_m) / 2, 0.5, 0.04, 0.0, worlds,
                       {"calibrated": [15] * len(realistic_tags), "realistic": list(realistic_tags)})


def test_the_pick_treats_tag_differences_inside_the_rounds_noise_as_ties():
    leader = [9, 4, 11, 7, 12, 6, 10, 5, 8, 9]  # realistic rounds scatter 3-12 tags
    noisy = [8, 6, 10, 6, 12, 7, 9, 5, 7, 8]  # 0.3 fewer on average, 0.33 s.e. paired: a tie
    assert pick([_two_worlds(0, 10.0, 60.0, leader), _two_worlds(1, 9.0, 50.0, noisy)]).seed == 1
    always_one_less = [t - 1 for t in leader]  # the same 1 tag fewer every round: resolved
    assert pick([_two_worlds(0, 10.0, 60.0, leader),
                 _two_worlds(1, 9.0, 50.0, always_one_less)]).seed == 0



def test_a_paired_difference_has_the_standard_error_of_the_per_round_differences():
    mean, se = paired_difference([1, 2, 3], [2, 4, 3])  # differences 1, 2, 0
    assert mean == pytest.approx(1.0) and se == pytest.approx(1 / np.sqrt(3))
    assert paired_difference([5], [7]) == (2.0, 0.0)  # one round: nothing to tell the noise by

def test_the_pick_weighs_each_worlds_distance_against_that_worlds_least():
    tags = [9, 4, 11, 7, 12, 6, 10, 5, 8, 9]
    # mean metres favour seed 0 (35 against 36); per world it is 25 % longer in one and level in the other
    a, b = _two_worlds(0, 10.0, 60.0, tags), _two_worlds(1, 8.0, 64.0, tags)
    assert a.mean_distance_m < b.mean_distance_m and pick([a, b]).seed == 1



def test_where_every_seed_is_behind_in_some_world_the_pick_weighs_tags_per_world():
    # seed 0 localizes 1 more of 26 calibrated tags every round, seed 1 2 more of 16 realistic ones
    a = _two_worlds(0, 17.0, 50.0, [14] * 10)
    b = _two_worlds(1, 27.0, 70.0, [16] * 10)
    a.worlds["calibrated"]["converged_tags_mean"] = 26.0
    b.worlds["calibrated"]["converged_tags_mean"] = 25.0
    a.round_tags["calibrated"], b.round_tags["calibrated"] = [26] * 10, [25] * 10
    for f in (a, b):
        f.worlds["calibrated"]["all_converged_share"] = 0.7
    # relative tags: seed 0 (1 + 14/16) / 2 = 0.94, seed 1 (25/26 + 1) / 2 = 0.98: 1, though it flies more
    assert pick([a, b]).seed == 1

def test_held_out_scenes_span_the_training_tag_counts():
    scenes = held_out_scenes(10, load_settings("calibrated"))  # [train] tags = [5, 50]
    sizes = [len(s.tags) for s in scenes]
    assert sizes == held_out_tag_counts(10, load_settings("calibrated"))
    assert sizes == sorted(sizes) and sizes[0] <= 10 and sizes[-1] >= 45
    assert len({s.extra["name"] for s in scenes}) == 10
    # a one-value range (the thesis world) keeps the 15-tag scenes of the evaluation stream
    fixed = held_out_scenes(3, load_settings(str(THESIS_WORLD)))
    assert [s.tags for s in fixed] == [s.tags for s in evaluation_scenes(3, HELD_OUT_SEED)]

@pytest.mark.slow  # two tiny trainings and their held-out rounds
def test_train_seeds_reports_every_seed_and_ships_the_pick(tmp_path, capsys):
    rc = main(["train", "--out", str(tmp_path), "--seeds", "2", "--timesteps", "128", "--envs", "1",
               "--scene-pool", "2", "--max-steps", "2", "--held-out-rounds", "2",
               "--config", str(SMALL_WORLDS)])
    assert rc == 0
    meta = json.loads((tmp_path / "policy.json").read_text())
    chosen = meta["selection"]
    assert [s["seed"] for s in chosen["seeds"]] == [0, 1]
    figures = [SeedFigures(**s) for s in chosen["seeds"]]
    assert chosen["seed"] == pick(figures).seed == meta["seed"]
    assert (tmp_path / "policy.zip").read_bytes() == \
        (tmp_path / f"seed-{chosen['seed']}" / "policy.zip").read_bytes()
    table = capsys.readouterr().out
    lines = table.splitlines()  # a header, then one line per seed and world
    assert lines[0].split()[:2] == ["seed", "world"]
    assert [line.split()[:2] for line in lines[1:]] == [
        ["0", "calibrated"], ["0", "realistic"], ["1", "calibrated"], ["1", "realistic"]]
    assert all(len(s["round_tags"]["realistic"]) == 2 for s in chosen["seeds"])  # 2 held-out rounds
    assert main(["simulate", "--scene", "store", "--planner", f"ppo:{tmp_path / 'policy.zip'}",
                 "--max-steps", "1", "--no-db", "--quiet", "--json", str(tmp_path / "r.json")]) == 0
