"""Imitation: behaviour cloning then DAgger teaches the policy network an expert's choices."""

import json

import numpy as np
import pytest

from rlsar.config import Settings
from rlsar.planning.observation import action_to_setpoint, setpoint_to_action
from rlsar.records import Scene, SceneTag

FIVE = Scene(tuple(SceneTag(f"T{i}", x, y, z) for i, (x, y, z) in enumerate(
    [(0.4, 0.5, 0.3), (1.1, 1.6, 0.9), (1.9, 0.7, 0.2), (2.6, 1.4, 0.6), (1.5, 1.0, 1.1)])))
FAST = Settings().replace("grid", dx=0.25, dy=0.25, dz=0.4).replace("sim", read_rate_hz=40.0)


def test_a_setpoint_and_its_action_map_onto_each_other():
    settings = Settings()
    for setpoint in ((0.0, 0.0), (3.0, 2.0), (1.25, 0.5), (2.9, 1.1)):
        action = setpoint_to_action(setpoint, settings)
        assert np.all(np.abs(action) <= 1.0)
        assert action_to_setpoint(action, settings) == pytest.approx(setpoint, abs=1e-6)
    assert setpoint_to_action((9.0, -4.0), settings) == pytest.approx((1.0, -1.0))  # clipped


def test_greedy_labels_without_counting_flight_and_flies_the_same_as_before():
    """choose + flew is next_setpoint: the same setpoints, whichever way it is driven."""
    from rlsar.planning.greedy import GreedyPlanner
    from rlsar.session import Session
    from rlsar.sim.scanner import SimScanner

    def fly(by_label: bool) -> list[tuple[float, float]]:
        session = Session(SimScanner(FIVE, FAST, rng=np.random.default_rng(3)), FAST, max_steps=4)
        planner = GreedyPlanner()
        planner.reset(FAST, rng=np.random.default_rng(0))
        session.begin()
        chosen = []
        while not (session.all_converged or session.truncated):
            state = session.state()
            if by_label:
                first, again = planner.choose(state), planner.choose(state)
                assert first == again  # a label leaves no trace
                planner.flew(state.antenna, first)
            else:
                first = planner.next_setpoint(state)
            chosen.append(first)
            session.advance(first)
        return chosen

    planned = fly(by_label=False)
    assert len(planned) == 4 and fly(by_label=True) == planned


pytest.importorskip("stable_baselines3")


@pytest.mark.slow  # about 30 s: 3 rounds of 2 episodes and their fits
def test_imitation_makes_a_policy_that_acts_as_the_expert_on_the_states_it_saw(tmp_path):
    from rlsar.planning.imitation import _episode, _new_model, imitate
    from rlsar.planning.ppo import PPOPlanner
    from rlsar.planning.registry import make_planner
    from rlsar.session import Session
    from rlsar.sim.scanner import SimScanner

    path = imitate(tmp_path, expert="greedy", settings=FAST, scene=FIVE, rounds=3, episodes=2,
                   max_steps=6, workers=1)
    meta = json.loads((tmp_path / "policy.json").read_text())
    history = meta["imitation"]["history"]
    assert [r["beta"] for r in history] == [1.0, 0.5, 0.25] and all(r["samples"] > 0 for r in history)
    learner = PPOPlanner(path)
    # on the states it was taught, the policy goes where greedy would; an untrained one does not
    data = np.load(tmp_path / "imitation.npz")
    assert len(data["obs"]) == sum(r["samples"] for r in history) == len(data["actions"])
    taught = learner.model.predict(data["obs"], deterministic=True)[0]
    untrained = _new_model(FAST, FIVE, 6, seed=0).predict(data["obs"], deterministic=True)[0]
    taught_error = np.abs(taught - data["actions"]).mean()
    blind_error = np.abs(untrained - data["actions"]).mean()
    assert taught_error < 0.05 < 0.3 < blind_error, (taught_error, blind_error)
    # each label is greedy's choice at that state: an episode flown by greedy labels its own path
    episode = _episode((FAST, FIVE, "greedy", None, 1.0, 999, 6, "setpoint"))
    assert len(episode["obs"]) == len(episode["actions"]) == len(episode["returns"]) >= 1
    session = Session(SimScanner(FIVE, FAST, rng=np.random.default_rng(1)), FAST, max_steps=3)
    session.run(make_planner(f"ppo:{path}"), rng=np.random.default_rng(0))
    assert session.steps >= 1  # an ordinary policy.zip: the planner flies it


def test_train_refuses_zero_interactions_without_an_expert_and_a_plan_over_several_rounds(
        tmp_path, capsys):
    from rlsar.cli import main

    assert main(["train", "--out", str(tmp_path), "--timesteps", "0"]) == 2
    assert "0 interactions train nothing" in capsys.readouterr().err
    assert main(["train", "--out", str(tmp_path), "--imitate", "hindsight",
                 "--imitation-rounds", "2"]) == 2
    assert "takes --imitation-rounds 1 (behaviour cloning), got 2" in capsys.readouterr().err
    assert main(["train", "--out", str(tmp_path), "--imitate", "spiral"]) == 2
    assert "'spiral' is not one of 'greedy', 'lookahead', 'oracle', 'hindsight'" in \
        capsys.readouterr().err


def test_an_imitation_fits_an_earlier_one_s_states_with_its_own_and_refuses_another_shape(tmp_path):
    from rlsar.errors import ConfigError
    from rlsar.planning.imitation import imitate

    first, second = tmp_path / "first", tmp_path / "second"
    imitate(first, expert="greedy", settings=FAST, scene=FIVE, rounds=1, episodes=1, max_steps=2,
            workers=1, action="candidate")
    imitate(second, expert="greedy", settings=FAST, scene=FIVE, rounds=1, episodes=1, max_steps=2,
            workers=1, seed=1, action="candidate", init_from=first / "policy.zip",
            data_from=first / "imitation.npz")
    old, both = np.load(first / "imitation.npz"), np.load(second / "imitation.npz")
    meta = json.loads((second / "policy.json").read_text())["imitation"]
    assert len(both["obs"]) == len(old["obs"]) + meta["history"][0]["samples"]
    np.testing.assert_array_equal(both["obs"][:len(old["obs"])], old["obs"])
    assert meta["init_from"] == "policy.zip"
    with pytest.raises(ConfigError, match="its states are"):
        imitate(tmp_path / "third", expert="greedy", settings=FAST, scene=FIVE, rounds=1,
                episodes=1, max_steps=2, workers=1, action="setpoint",
                data_from=first / "imitation.npz")
