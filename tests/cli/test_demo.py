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
