"""`rlsar calibrate region`: the spread the packaged configurations take, fitted as a user would."""

import re

import pytest

from rlsar.cli import main
from rlsar.experiments.calibration import fit_region


def test_calibrate_region_fits_a_spread_that_holds_its_level(capsys):
    rc = main(["calibrate", "region", "--config", "calibrated", "--episodes", "2",
               "--planners", "greedy", "--tags", "5", "--workers", "1", "--level", "0.9"])
    out = capsys.readouterr().out
    assert rc == 0, out
    sigma = float(re.search(r"^region_sigma = ([0-9.]+)", out, re.M).group(1))
    assert 0.05 < sigma < 5.0
    held = float(re.search(r"greedy +holds the tag: every step ([0-9.]+)", out).group(1))
    assert held >= 0.9 - 1e-9  # the level it was fitted at holds on the sessions it was fitted on


@pytest.mark.parametrize(("args", "needle"), [
    (["--level", "1.5"], "--level"),
    (["--tags", "five"], "--tags"),
    (["--planners", "nobody"], "nobody"),
    (["--config", "realstic"], "realstic"),
    (["--rooms", "0.3"], "--rooms"),
    (["--rooms", "0.3:1.5"], "--rooms"),
])
def test_calibrate_region_refuses_bad_arguments_in_one_line(args, needle, capsys):
    assert main(["calibrate", "region", *args]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("rlsar: error:") and needle in err[0], err


def test_the_sessions_of_a_fit_across_rooms_fly_in_those_rooms():
    def fit(rooms):
        return fit_region("realistic", episodes=2, planners=("greedy",), tags=(5,), workers=1,
                          rooms=rooms)
    bare, strong = fit(((0.0, 0.0),)), fit(((0.6, 0.4),))
    assert bare.sessions == strong.sessions == 2
    assert strong.sigmas[0] > bare.sigmas[0]  # a room with strong bounces needs a wider spread
    mixed = fit(((0.0, 0.0), (0.6, 0.4)))  # session 0 in the first room, session 1 in the second
    assert mixed.tag_steps != bare.tag_steps or mixed.sigmas != bare.sigmas
