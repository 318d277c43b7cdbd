import json

import pytest

from rlsar.cli import main

pytest.importorskip("stable_baselines3")


@pytest.mark.slow  # the whole demo: a simulated session, the twin and the figures
def test_demo_localizes_the_store_with_the_shipped_policy(tmp_path, capsys):
    rc = main(["demo", "--out", str(tmp_path)])
    assert rc == 0
    result = json.loads((tmp_path / "result.json").read_text())
    assert result["planner"] == "ppo" and len(result["tags"]) == 15
    located = [t["error_m"] for t in result["tags"] if t["converged"]]
    assert located and max(located) < 0.35  # converged tags lie within the eq. 3.13 box
    for name in ("map.png", "twin.rrd", "inventory.sqlite"):
        assert (tmp_path / name).stat().st_size > 1000, name
    assert "mean 3D error" in capsys.readouterr().out


def test_a_demo_that_fails_midway_leaves_its_folder_as_it_was(tmp_path, monkeypatch, capsys):
    """The files are staged and moved in at the end; a failure removes the staged ones."""
    from rlsar.errors import InputDataError
    from rlsar.experiments import episode

    (tmp_path / "result.json").write_text('{"an": "earlier demo"}')
    (tmp_path / f".{tmp_path.name}-partial-killed").mkdir()  # what a kill -9 left behind

    def fails_midway(scene, settings, planner, seed, *, listeners, record):
        record.mkdir(parents=True)
        (record / "measurements.csv").write_text("t,epc\n")  # half a recording
        raise InputDataError(f"{record}: No space left on device")

    monkeypatch.setattr(episode, "run_episode", fails_midway)
    assert main(["demo", "--out", str(tmp_path), "--planner", "greedy"]) == 2
    assert "No space left on device" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["inventory.sqlite", "result.json"]
    assert (tmp_path / "result.json").read_text() == '{"an": "earlier demo"}'
    from rlsar.inventory import Inventory

    inv = Inventory(tmp_path / "inventory.sqlite", readonly=True)
    (run,) = inv.runs()
    inv.close()
    assert run["finished_at"] is not None and "No space left on device" in run["aborted"]


def test_the_demo_names_rerun_by_its_path_when_it_is_not_on_path(tmp_path, monkeypatch):
    """rerun comes with the venv: 'open with: rerun …' failed where .venv/bin is not on PATH."""
    import shutil
    import sys

    from rlsar.cli import simulation

    monkeypatch.setattr(shutil, "which", lambda name: None)
    (tmp_path / "rerun").write_text("#!/bin/sh\n")
    monkeypatch.setattr(sys, "executable", str(tmp_path / "python"))
    assert simulation._rerun_command() == str(tmp_path / "rerun")
    (tmp_path / "rerun").unlink()
    assert simulation._rerun_command() == "rerun (pip install rerun-sdk)"
