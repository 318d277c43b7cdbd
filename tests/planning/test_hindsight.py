import numpy as np
import pytest

from rlsar.cli import main
from rlsar.config import load_settings
from rlsar.experiments.episode import run_episode
from rlsar.sim.scene import random_scene

RIVALS = ("greedy", "spiral", "random")


def _outcome(ep):
    return sum(e.converged for e in ep.result.estimates), ep.result.distance_m


@pytest.mark.slow  # the search simulates a few hundred scans
@pytest.mark.parametrize("seed", [0])
def test_hindsight_is_a_bound_on_every_other_planner_of_the_same_round(seed):
    """Realistic radio, where planners differ: hindsight localizes at least as many tags as the best
    rival, and at the same count flies no further (same scene, same reader draws, same seed)."""
    settings = load_settings("realistic")
    scene = random_scene(5, rng=np.random.default_rng(200 + seed))
    bound = run_episode(scene, settings, "hindsight", seed, max_steps=3, keep_events=False)
    converged, distance = _outcome(bound)
    for name in RIVALS:
        theirs, their_distance = _outcome(run_episode(scene, settings, name, seed, max_steps=3,
                                                      keep_events=False))
        assert converged > theirs or (converged == theirs and distance <= their_distance + 1e-9), name
    again = run_episode(scene, settings, "hindsight", seed, max_steps=3, keep_events=False)
    assert _outcome(again) == (converged, distance)  # one seed, one episode
    # the distance bound: at least the bound's tags, in no more travel
    shortest, shortest_m = _outcome(run_episode(scene, settings, "hindsight-distance", seed,
                                                max_steps=3, keep_events=False))
    assert shortest >= converged and shortest_m <= distance + 1e-9


def test_hindsight_is_refused_on_a_real_track(capsys):
    rc = main(["run", "--track", "emulator", "--reader", "sim", "--scene", "store",
               "--planner", "hindsight", "--json", "/dev/null", "--no-db"])
    assert rc == 2
    assert "runs in the simulator only" in capsys.readouterr().err


def test_the_report_gives_each_distance_as_a_ratio_to_hindsight(tmp_path):
    from rlsar.experiments.evaluate import evaluate
    from rlsar.sim.scene import store_scene

    evaluate(store_scene(), load_settings("calibrated"), ["greedy", "hindsight", "hindsight-distance"],
             1, 0, tmp_path, max_steps=2, workers=1)
    report = (tmp_path / "report.md").read_text()
    assert "÷ hindsight | ÷ distance bound |" in report
    head = next(line for line in report.splitlines() if "÷ hindsight" in line)
    rows = [line for line in report.splitlines() if line.count("|") == head.count("|")]
    (own,) = [line for line in rows if line.startswith("| hindsight |")]
    (shortest,) = [line for line in rows if line.startswith("| hindsight-distance |")]
    assert shortest.rstrip().endswith(" 1.00 |")  # its own distance over itself
    assert float(own.split("|")[-2]) >= 1.0  # the tag bound flies at least the distance bound
