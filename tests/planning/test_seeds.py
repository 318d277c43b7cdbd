import json
from pathlib import Path

import pytest

from rlsar.cli import main
from rlsar.experiments.selection import SeedFigures, pick

SMALL_WORLDS = Path(__file__).resolve().parents[1] / "small_worlds.toml"  # cheap training worlds


def test_the_pick_is_the_least_distance_among_seeds_that_converge_every_tag():
    figures = [SeedFigures(0, 9.0, 1.0, 0.02, 15), SeedFigures(1, 7.0, 0.9, 0.02, 14),
               SeedFigures(2, 8.0, 0.96, 0.03, 15)]
    assert pick(figures).seed == 2  # seed 1 flies less but misses tags in 10 % of rounds
    assert pick([SeedFigures(0, 9.0, 0.5, 0.02, 9), SeedFigures(1, 7.0, 0.4, 0.02, 8)]).seed == 0
    # no round converges every tag (the realistic preset): the most tags, not the shortest flight
    assert pick([SeedFigures(0, 35.0, 0.0, 0.05, 7.2), SeedFigures(1, 30.0, 0.0, 0.05, 6.0)]).seed == 0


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
    assert table.splitlines()[0].split()[0] == "seed" and len(table.splitlines()) == 3
    assert main(["simulate", "--scene", "store", "--planner", f"ppo:{tmp_path / 'policy.zip'}",
                 "--max-steps", "1", "--no-db", "--quiet", "--json", str(tmp_path / "r.json")]) == 0
