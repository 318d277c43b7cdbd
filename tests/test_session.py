import json
import subprocess
import sys
import time

import numpy as np
import pytest

from rlsar.cli import main
from rlsar.config import Settings, TrackConfig
from rlsar.experiments.episode import run_episode
from rlsar.planning.baselines import spiral_corners
from rlsar.records import Scene, SceneTag, read_feedback, read_trajectory, write_scene
from rlsar.session import Session
from rlsar.sim.scanner import SimScanner

TINY = Scene((SceneTag("A1", 1.2, 0.8, 0.6), SceneTag("B2", 2.0, 1.3, 0.2)))


def test_session_ends_when_every_tag_converges():
    settings = Settings().replace("convergence", dop=0.2)
    ep = run_episode(TINY, settings, "random", seed=1, max_steps=20)
    assert ep.result.all_converged and ep.result.steps < 20
    assert np.nanmax(np.linalg.norm(ep.errors(), axis=1)) < 0.3


def test_session_stops_at_the_step_limit_otherwise():
    settings = Settings()  # the thesis' DoP bound is out of reach of the simulated read rate
    ep = run_episode(TINY, settings, "random", seed=1, max_steps=3)
    assert ep.result.steps == 3 and not ep.result.all_converged
    assert all(e.position is not None for e in ep.result.estimates)  # last estimates stand


def test_with_patience_the_session_gives_up_on_a_tag_it_cannot_read():
    from rlsar.planning.registry import make_planner

    settings = Settings().replace("convergence", dop=0.2)  # A1 and B2 converge, GHOST is never read
    ends = {}
    for patience in (0, 2):
        s = settings.replace("convergence", patience=patience)
        session = Session(SimScanner(TINY, s, rng=np.random.default_rng(1)), s,
                          targets=["A1", "B2", "GHOST"], max_steps=12)
        result = session.run(make_planner("random"), rng=np.random.default_rng(2))
        counts = [sum(e.converged for e in ev.estimates) for ev in result.events]
        assert counts[-1] == 2 and not result.all_converged and session.truncated
        last_progress = counts.index(2)
        ends[patience] = (result.steps, last_progress)
    assert ends[0][0] == 12  # no patience: flies to the step limit
    steps, last_progress = ends[2]
    assert last_progress < 10 and steps == last_progress + 2  # two scans localized nothing new: stop


def test_total_distance_is_the_geometric_length_flown():
    ep = run_episode(TINY, Settings(), "random", seed=2, max_steps=4)
    pts = [ep.result.events[0].path[0]] + [p for e in ep.result.events for p in e.path[1:]]
    length = float(np.hypot(*np.diff(np.asarray(pts), axis=0).T).sum())
    assert ep.result.distance_m == pytest.approx(length, rel=1e-12)
    assert ep.result.events[0].distance_m == pytest.approx(6.0)  # tau_init


def test_spiral_visits_the_border_first_and_shrinks_by_10_cm_per_loop():
    corners = spiral_corners(TrackConfig())
    assert corners[:4] == [(0.0, 0.0), (0.0, 2.0), (3.0, 2.0), (3.0, 0.0)]
    assert corners[4:8] == [(0.1, 0.1), (0.1, 1.9), (2.9, 1.9), (2.9, 0.1)]
    inward = corners[: len(corners) // 2 + 1]
    xs = [c[0] for c in inward[::4]]
    np.testing.assert_allclose(np.diff(xs), 0.1, atol=1e-9)
    assert corners[-1] == (0.0, 0.0)  # and back out to the border


def test_same_seed_same_json():
    a = run_episode(TINY, Settings(), "random", seed=5, max_steps=3).to_json()
    b = run_episode(TINY, Settings(), "random", seed=5, max_steps=3).to_json()
    c = run_episode(TINY, Settings(), "random", seed=6, max_steps=3).to_json()
    assert json.dumps(a) == json.dumps(b) and json.dumps(a) != json.dumps(c)


def test_events_reach_listeners_once_per_scan():
    seen = []
    scanner = SimScanner(TINY, Settings(), rng=np.random.default_rng(0))
    session = Session(scanner, Settings(), targets=["A1", "B2"], max_steps=2,
                      listeners=[seen.append])
    from rlsar.planning.baselines import SpiralPlanner

    session.run(SpiralPlanner(), rng=np.random.default_rng(0))
    assert [e.step for e in seen] == [0, 1, 2]
    assert seen[1].path[-1] == (0.0, 0.0)


def test_simulate_json_follows_spec_and_records_tau_init_alone(tmp_path):
    write_scene(TINY, tmp_path / "s.json")
    out = tmp_path / "o.json"
    rc = main(["simulate", "--scene", str(tmp_path / "s.json"), "--planner", "random",
               "--seed", "3", "--max-steps", "0", "--record", str(tmp_path / "rec"),
               "--json", str(out), "--quiet"])
    assert rc == 0
    data = json.loads(out.read_text())
    assert list(data)[:6] == ["planner", "seed", "steps", "total_distance_m", "all_converged",
                              "tags"]
    assert data["steps"] == 0 and data["total_distance_m"] == pytest.approx(6.0)
    tag = data["tags"][0]
    for key in ("epc", "x", "y", "z", "truth", "error_m", "converged"):
        assert key in tag
    assert set(tag["truth"]) == {"x", "y", "z"}
    assert len(read_trajectory(tmp_path / "rec" / "trajectory.json")) == 5
    fb = read_feedback(tmp_path / "rec" / "feedback.csv")
    assert fb.t[-1] - fb.t[0] == pytest.approx(360.0, abs=0.01)
    # the recording localizes again offline, to the same estimates
    again = tmp_path / "again.json"
    assert main(["localize", "-m", str(tmp_path / "rec" / "measurements.csv"),
                 "-f", str(tmp_path / "rec" / "feedback.csv"), "--config", "calibrated",
                 "--targets", "A1,B2", "--json", str(again)]) == 0
    loc = {t["epc"]: t for t in json.loads(again.read_text())["tags"]}
    for t in data["tags"]:
        assert (loc[t["epc"]]["x"], loc[t["epc"]]["y"]) == (t["x"], t["y"])
        # every key of the localize entry is in the simulate entry (the region among them)
        assert set(loc[t["epc"]]) <= set(t), set(loc[t["epc"]]) - set(t)
        assert t["region"] == loc[t["epc"]]["region"]


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["--planner", "nope"], "unknown planner 'nope'"),
        (["--scene", "missing.json"], "scene file not found"),
        (["--scene", "OUTSIDE"], "is outside the region"),
    ],
)
def test_simulate_bad_input_exits_2(tmp_path, args, needle):
    write_scene(TINY, tmp_path / "s.json")
    write_scene(Scene((SceneTag("Z", 3.5, 1.0, 0.5),)), tmp_path / "out.json")
    scene = str(tmp_path / "s.json")
    if args[0] == "--scene":
        scene = str(tmp_path / ("out.json" if args[1] == "OUTSIDE" else args[1]))
        args = []
    proc = subprocess.run([sys.executable, "-m", "rlsar.cli", "simulate", "--scene", scene,
                           *args, "--json", str(tmp_path / "r.json")],
                          capture_output=True, text=True, check=False)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0]
    assert not (tmp_path / "r.json").exists()


@pytest.mark.parametrize("preset", ["calibrated", "realistic"])
def test_a_fork_is_independent_and_equals_a_deep_copy(preset):
    """Session.fork shares what never changes; neither copy may see the other's scans."""
    import copy

    from rlsar.config import load_settings
    from rlsar.sim.scene import random_scene, settings_for_scene

    rng = np.random.default_rng(3)
    scene = random_scene(12, rng=rng, hidden_share=0.5)
    settings = settings_for_scene(load_settings(preset).replace("sim", read_rate_hz=100.0), scene)
    session = Session(SimScanner(scene, settings, rng=rng), settings, targets=scene.epcs,
                      keep_events=False)
    session.begin()
    assert not session.all_converged  # open tags, whose state a fork must copy
    reference = copy.deepcopy(session)
    twin = session.fork(session.scanner.fork())
    steps = [(2.5, 0.4), (0.3, 1.9), (2.0, 2.0)]
    for p in steps[::-1]:  # the twin flies elsewhere first: the original must not notice
        twin.advance(p)
    twin = session.fork(session.scanner.fork())
    for p in steps:
        for s in (twin, session, reference):
            s.advance(p)
    for s in (twin, session):
        assert s.estimates == reference.estimates
        assert s.distance_m == reference.distance_m
        for epc in scene.epcs:
            np.testing.assert_array_equal(s.localizer.hologram(epc),
                                          reference.localizer.hologram(epc))


def test_a_detached_fork_scanning_a_model_leaves_the_session_as_it_was():
    """The lookahead planner's what-ifs: reads of a model scene, other phases, other channels."""
    import copy

    from rlsar.config import load_settings
    from rlsar.records import Scene, SceneTag
    from rlsar.sim.scene import random_scene, settings_for_scene

    rng = np.random.default_rng(4)
    scene = random_scene(8, rng=rng)
    settings = settings_for_scene(load_settings("realistic").replace("sim", read_rate_hz=100.0), scene)
    session = Session(SimScanner(scene, settings, rng=rng), settings, targets=scene.epcs,
                      keep_events=False)
    session.begin()
    reference = copy.deepcopy(session)
    located = [e for e in session.estimates if e.position is not None and not e.converged]
    model = Scene(tuple(SceneTag(e.epc, *e.position) for e in located))
    imagined = session.fork(SimScanner(model, settings, rng=np.random.default_rng(9),
                                       start=session.scanner.position), detached=True)
    # no cluster is left open for the model's reads to continue: they start their own
    assert not imagined.localizer._tails and not any(s.open for s in imagined.localizer._tags.values())
    assert any(s.open for s in session.localizer._tags.values())
    imagined.advance((2.5, 1.5))
    for s in (session, reference):
        s.advance((0.5, 1.0))
    assert session.estimates == reference.estimates
    for epc in scene.epcs:
        np.testing.assert_array_equal(session.localizer.hologram(epc), reference.localizer.hologram(epc))


def test_simulate_killed_mid_run_leaves_its_recording_readable_up_to_the_last_scan(tmp_path):
    """kill -9 after τ_init: the folder holds every scan so far, in the published formats (issue 38)."""
    import signal

    from rlsar.records import read_recording, read_trajectory

    folder = tmp_path / "rec"
    proc = subprocess.Popen([sys.executable, "-m", "rlsar.cli", "simulate", "--scene", "store",
                             "--config", "thesis", "--planner", "lookahead", "--max-steps", "20",
                             "--no-db", "--quiet", "--record", str(folder), "--json",
                             str(tmp_path / "out.json")], stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    while not (folder / "trajectory.json").exists():  # written after the first scan
        assert proc.poll() is None and time.monotonic() < deadline, proc.stderr.read()
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.communicate(timeout=30)
    log, _ = read_recording(folder)
    moves = read_trajectory(folder / "trajectory.json")
    assert len(log.reads) > 1000 and len(log.feedback) > 100 and len(moves) >= 5  # τ_init at least
    assert (folder / "scene.json").exists() and not (tmp_path / "out.json").exists()


def test_a_recording_keeps_its_settings_and_replay_uses_them(tmp_path, capsys):
    """simulate --record writes settings.toml; replay takes it unless given --config."""
    write_scene(TINY, tmp_path / "s.json")
    assert main(["simulate", "--scene", str(tmp_path / "s.json"), "--planner", "random",
                 "--config", "realistic", "--seed", "3", "--max-steps", "0", "--no-db",
                 "--record", str(tmp_path / "rec"), "--json", str(tmp_path / "o.json"),
                 "--quiet"]) == 0
    kept = tmp_path / "rec" / "settings.toml"
    assert kept.read_text().startswith("# The settings this recording was made with")
    capsys.readouterr()
    outs = {}
    for name, extra in (("own", []), ("realistic", ["--config", "realistic"]),
                        ("calibrated", ["--config", "calibrated"])):
        assert main(["replay", str(tmp_path / "rec"), "--no-db", "--json",
                     str(tmp_path / f"{name}.json"), *extra]) == 0
        outs[name] = json.loads((tmp_path / f"{name}.json").read_text())["tags"]
        err = capsys.readouterr().err
        assert (f"using {kept}" in err) == (name == "own")
    assert outs["own"] == outs["realistic"] != outs["calibrated"]
