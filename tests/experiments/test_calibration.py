"""`rlsar calibrate region`: the spread the packaged configurations take, fitted as a user would."""

import re

import pytest

from rlsar.cli import main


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
])
def test_calibrate_region_refuses_bad_arguments_in_one_line(args, needle, capsys):
    assert main(["calibrate", "region", *args]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("rlsar: error:") and needle in err[0], err
