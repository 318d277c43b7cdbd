"""Reference tags in operation: each session says how its region fared on the surveyed tags."""

import json

from rlsar.cli import main
from rlsar.sim.scene import store_scene


def _survey(path, shift_m=0.0):
    tags = [{"epc": t.epc, "x": t.x + shift_m, "y": t.y, "z": t.z} for t in store_scene().tags[:6]]
    path.write_text(json.dumps({"tags": tags}))


def _simulate(tmp_path, survey, capsys):
    (tmp_path / "site.toml").write_text(
        f'extends = "calibrated"\n[site]\nreference_tags = "{survey}"\nreference_min_coverage = 0.8\n')
    out = tmp_path / "out.json"
    code = main(["simulate", "--scene", "store", "--config", str(tmp_path / "site.toml"),
                 "--planner", "spiral", "--max-steps", "2", "--json", str(out), "--no-db", "--quiet"])
    return code, json.loads(out.read_text()) if out.exists() else None, capsys.readouterr().err


def test_a_session_reports_its_reference_tags_in_a_line_and_the_json(tmp_path, capsys):
    _survey(tmp_path / "survey.json")
    code, data, err = _simulate(tmp_path, tmp_path / "survey.json", capsys)
    assert code == 0
    assert data["region_source"] == "simulation"  # the packaged spread, no site fit
    ref = data["reference"]
    assert ref["surveyed"] == 6 and 0 < ref["located"] <= 6 and 0 <= ref["held"] <= ref["located"]
    assert ref["mean_error_m"] < 0.2
    line = next(ln for ln in err.splitlines() if ln.startswith("rlsar: reference tags:"))
    assert f"{ref['located']} of 6 located" in line and "mean error" in line


def test_reference_tags_that_moved_make_every_session_warn(tmp_path, capsys):
    _survey(tmp_path / "moved.json", shift_m=0.5)  # the racks were moved half a metre
    code, data, err = _simulate(tmp_path, tmp_path / "moved.json", capsys)
    assert code == 0 and data["reference"]["held"] == 0
    assert "below site.reference_min_coverage = 0.8" in err and "rlsar calibrate site" in err


def test_a_missing_reference_file_is_refused_before_the_session(tmp_path, capsys):
    code, data, err = _simulate(tmp_path, tmp_path / "nowhere.json", capsys)
    assert code == 2 and data is None
    assert err.strip().splitlines()[-1].startswith("rlsar: error: site.reference_tags: ")
