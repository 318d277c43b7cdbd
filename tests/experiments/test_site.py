"""``rlsar calibrate site``: the phase centre and the region's spread fitted on surveyed tags.

The recordings are simulated sessions whose reported carriage positions are shifted by a known
amount, as an antenna mounted off the carriage's reference point would make them: the fit must
find the shift, and the region fitted on the other recordings must hold the left-out tags.
"""

import json
import shutil

import numpy as np
import pytest

from rlsar.cli import main
from rlsar.config import load_settings
from rlsar.records import Feedback, read_feedback, write_feedback, write_scene
from rlsar.sim.scene import random_scene

OFFSET = (0.03, -0.02)  # [m] the phase centre from the carriage's reported position


@pytest.fixture(scope="module")
def recordings(tmp_path_factory):
    root = tmp_path_factory.mktemp("site")
    out = []
    for i in range(3):
        scene = random_scene(12, rng=np.random.default_rng([41, i]))
        write_scene(scene, root / f"scene{i}.json")
        folder = root / f"r{i}"
        assert main(["simulate", "--scene", str(root / f"scene{i}.json"), "--config", "calibrated",
                     "--planner", "spiral", "--max-steps", "2", "--seed", str(i), "--record",
                     str(folder), "--json", str(root / f"r{i}.json"), "--no-db", "--quiet"]) == 0
        fb = read_feedback(folder / "feedback.csv")
        write_feedback(Feedback.from_columns(fb.t, fb.x - OFFSET[0], fb.y - OFFSET[1]),
                       folder / "feedback.csv")
        surveyed = json.loads((folder / "scene.json").read_text())
        surveyed["tags"] = surveyed["tags"][:8]  # 8 of 12 tags surveyed
        (folder / "scene.json").write_text(json.dumps(surveyed))
        out.append(folder)
    return out


@pytest.mark.slow  # three simulated sessions and a leave-one-out fit
def test_the_site_fit_finds_the_phase_centre_and_holds_left_out_tags(recordings, tmp_path, capsys):
    out = tmp_path / "site.toml"
    args = ["calibrate", "site", "--config", "calibrated", "--out", str(out)]
    for folder in recordings:
        args += ["--recording", str(folder)]
    assert main(args) == 0
    text = out.read_text()
    assert text.startswith("# rlsar calibrate site: fitted on ") and 'extends = "calibrated"' in text
    settings = load_settings(str(out))
    assert settings.sar.region_source.startswith("site: ") and "held left out" in settings.sar.region_source
    dx, dy, dz = settings.track.antenna_offset_m
    assert abs(dx - OFFSET[0]) < 0.004 and abs(dy - OFFSET[1]) < 0.004 and abs(dz) < 0.01, (dx, dy, dz)
    loro = next(line for line in text.splitlines() if "leave-one-recording-out" in line)
    held = float(loro.split("held ")[1].split("%")[0]) / 100
    base = next(line for line in text.splitlines() if "the base configuration" in line)
    base_held = float(base.split("held ")[1].split("%")[0]) / 100
    assert held >= 0.85 and held > base_held, text
    assert "leave-one-recording-out" in capsys.readouterr().err


def _one_line(capsys, *needles):
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("rlsar: error:"), err
    for needle in needles:
        assert needle in err[0], err[0]


def test_bad_site_recordings_are_one_line_naming_the_file(recordings, tmp_path, capsys):
    source = recordings[0]

    def copy(name):
        target = tmp_path / name
        shutil.copytree(source, target)
        return target

    cases = []
    no_scene = copy("no-scene")
    (no_scene / "scene.json").unlink()
    cases.append((no_scene, ("scene.json", "surveyed positions")))
    no_feedback = copy("no-feedback")
    (no_feedback / "feedback.csv").unlink()
    cases.append((no_feedback, ("no feedback.csv",)))
    outside = copy("outside")
    scene = json.loads((outside / "scene.json").read_text())
    scene["tags"][0]["x"] = 3000.0  # millimetres for metres
    (outside / "scene.json").write_text(json.dumps(scene))
    cases.append((outside, ("outside the region", scene["tags"][0]["epc"])))
    unheard = copy("unheard")
    scene = json.loads((unheard / "scene.json").read_text())
    for k, tag in enumerate(scene["tags"]):
        tag["epc"] = f"NEVER{k}"
    (unheard / "scene.json").write_text(json.dumps(scene))
    cases.append((unheard, ("no surveyed tag was heard",)))
    for folder, needles in cases:
        code = main(["calibrate", "site", "--config", "calibrated", "--recording", str(folder),
                     "--out", str(tmp_path / "never.toml")])
        assert code == 2, folder
        _one_line(capsys, *needles)
    assert not (tmp_path / "never.toml").exists()


def test_the_fitted_spread_holds_the_level_alone_whatever_the_jackknife_says():
    from rlsar.experiments.site_spread import TagScore, fit_spread

    rng = np.random.default_rng(5)
    box = (0.02, 0.02, 0.05)
    tags = [TagScore("r", f"t{i}", tuple(rng.normal(0, 0.01, 3)), box, 0.9) for i in range(30)]
    tags += [TagScore("r", f"w{i}", (0.0, 0.0, 0.3), box, 0.9) for i in range(5)]
    seen = [TagScore(t.recording, t.epc, t.error, t.half_box, t.coherence, (0.0, 0.0, 0.2))
            for t in tags]
    assert fit_spread(seen, 0.9, 0.95) == fit_spread(tags, 0.9, 0.95)


def test_a_fit_that_holds_fewer_left_out_tags_than_the_base_keeps_the_base_spread(tmp_path):
    from rlsar.experiments.site import SiteFit
    from rlsar.experiments.site_spread import Spread

    def fit(base_held):
        return SiteFit("realistic", 3, 30, 0.95, (True, True, True), (0.0, 0.0, 0.0), (0.5, 0.5),
                       Spread(1.37, (0.5, 0.5, 1.0), (0.0, 0.0, 0.0)),
                       (("a", 10, 9, 0.1), ("b", 10, 8, 0.1), ("c", 10, 9, 0.1)), base_held, 0.1)

    kept = fit(0.9)  # the fit held 26 of 30 left out (86.7 %), the base 90 %
    assert kept.keeps_base
    (tmp_path / "kept.toml").write_text(kept.toml())
    settings = load_settings(str(tmp_path / "kept.toml"))
    assert settings.sar.region_sigmas == load_settings("realistic").sar.region_sigmas
    assert settings.sar.region_source.startswith("simulation (a site check on 30 ")
    fitted = fit(0.5)
    assert not fitted.keeps_base
    (tmp_path / "fitted.toml").write_text(fitted.toml())
    settings = load_settings(str(tmp_path / "fitted.toml"))
    assert settings.sar.region_sigma == pytest.approx(1.37) and settings.sar.region_sigmas == ()
    assert settings.sar.region_source.startswith("site: 30 reference-tag sightings")
