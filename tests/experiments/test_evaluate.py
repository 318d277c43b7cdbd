import json

from rlsar.cli import main
from rlsar.records import Scene, SceneTag, write_scene

EXPECTED = ["fig5-1_error_vs_confidence.png", "fig5-2_interval_filter_cdf.png",
            "fig6-1_axis_error_cdf.png", "fig6-2_3d_error_cdf.png", "fig6-3_error_vs_distance.png",
            "fig6-4_error_per_planner.png", "fig6-5_distance_per_planner.png",
            "region_calibration.png"]


def test_evaluate_two_rounds_writes_every_file(tmp_path):
    scene = Scene((SceneTag("A1", 1.2, 0.8, 0.6), SceneTag("B2", 2.0, 1.3, 0.2, los=False)))
    write_scene(scene, tmp_path / "s.json")
    out = tmp_path / "ev"
    rc = main(["evaluate", "--scene", str(tmp_path / "s.json"), "--planners", "random,spiral",
               "--rounds", "2", "--max-steps", "2", "--workers", "2", "--out", str(out)])
    assert rc == 0
    data = json.loads((out / "results.json").read_text())
    assert {(r["planner"], r["round"]) for r in data["results"]} == {
        (p, i) for p in ("random", "spiral", "random-nofilter") for i in (0, 1)}
    for name in EXPECTED:
        png = (out / name).read_bytes()
        assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 10_000, name
    report = (out / "report.md").read_text()
    assert "| random | 2 |" in report and "| spiral | 2 |" in report and "57.26" in report
    assert "region holds the tag, every step" in report and "Nominal against measured" in report


def test_random_scene_evaluation_gives_each_round_its_own_unseen_scene(tmp_path):
    from rlsar.sim.scene import evaluation_scenes

    a, b = evaluation_scenes(2, seed=5, n_tags=3)
    assert [t.x for t in a.tags] != [t.x for t in b.tags]
    assert [t.x for t in evaluation_scenes(1, seed=6, n_tags=3)[0].tags] == [t.x for t in b.tags]
    out = tmp_path / "ev"
    rc = main(["evaluate", "--scene", "random", "--planners", "spiral", "--rounds", "2",
               "--max-steps", "1", "--workers", "1", "--seed", "5", "--out", str(out)])
    assert rc == 0
    data = json.loads((out / "results.json").read_text())
    assert [r["scene"] for r in data["results"]] == ["random-5", "random-6"]
    assert all(len(r["errors"]) == 15 for r in data["results"])
    assert data["scene"] == "2 scenes (random-5 … random-6)"
    rc = main(["evaluate", "--scene", "random", "--tags", "4", "--planners", "spiral", "--rounds",
               "1", "--max-steps", "1", "--workers", "1", "--seed", "5", "--out", str(out)])
    data = json.loads((out / "results.json").read_text())
    assert rc == 0 and len(data["results"][0]["errors"]) == 4


def test_tags_without_random_scenes_is_a_one_line_usage_error(tmp_path, capsys):
    rc = main(["evaluate", "--scene", "store", "--tags", "4", "--out", str(tmp_path / "ev")])
    err = capsys.readouterr().err
    assert rc == 2 and "--tags" in err and "--scene random" in err and "Traceback" not in err


def test_evaluate_runs_to_the_end_in_the_realistic_configuration(tmp_path):
    """It once ended in a matplotlib traceback (negative whiskers) after writing results.json."""
    out = tmp_path / "ev"
    rc = main(["evaluate", "--scene", "store", "--planners", "spiral,greedy", "--rounds", "1",
               "--max-steps", "1", "--workers", "1", "--config", "realistic", "--out", str(out)])
    assert rc == 0
    data = json.loads((out / "results.json").read_text())
    assert data["box"] == "region" and data["region_level"] == 0.95
    assert all(r["coverage"] and len(r["final"]) == 15 for r in data["results"])
    assert (out / "region_calibration.png").read_bytes()[:4] == b"\x89PNG"


def test_a_larger_store_gives_random_scenes_on_its_track(tmp_path, capsys):
    from rlsar.sim.scene import evaluation_scenes

    (scene,) = evaluation_scenes(1, seed=0, n_tags=50, track_x=6.0, track_y=2.0)
    assert scene.track["x"] == [0.0, 6.0] and len(scene.tags) == 50
    assert max(t.x for t in scene.tags) > 3.0 and all(0.0 <= t.x <= 6.0 for t in scene.tags)
    out = tmp_path / "ev"
    assert main(["evaluate", "--scene", "random", "--tags", "6", "--track-size", "6x2", "--planners",
                 "greedy", "--rounds", "1", "--max-steps", "1", "--workers", "1",
                 "--out", str(out)]) == 0
    capsys.readouterr()
    assert main(["evaluate", "--scene", "random", "--track-size", "6", "--out", str(out)]) == 2
    assert "expected LENGTHxWIDTH in metres" in capsys.readouterr().err
    assert main(["evaluate", "--scene", "random", "--track-size", "0.5x2", "--out", str(out)]) == 2
    assert "each side must be 1 to 100 m" in capsys.readouterr().err
