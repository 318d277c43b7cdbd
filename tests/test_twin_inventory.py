import sqlite3

import numpy as np
import pytest

from rlsar.cli import main
from rlsar.config import Settings
from rlsar.errors import InputDataError
from rlsar.experiments.episode import run_episode
from rlsar.inventory import _SCHEMA_V1, Inventory
from rlsar.mapview import draw_map
from rlsar.records import FurnitureBox, Scene, SceneTag, write_scene
from rlsar.sar.localizer import TagEstimate
from rlsar.sim.scene import settings_for_scene, store_scene
from rlsar.twin import Twin, read_ply

TINY = Scene((SceneTag("A1", 1.2, 0.8, 0.6), SceneTag("B2", 2.0, 1.3, 0.2)),
             furniture=(FurnitureBox((1.8, 2.2), (1.1, 1.5), (0.0, 0.6), "shelf",
                                     levels=(0.0, 0.3, 0.6)),))


def _entities(path):
    import rerun.chunk as ch

    store = ch.RrdReader(str(path)).store()
    tags = [c for c in store.stream() if str(c.entity_path) == "/world/tags"]
    return set(store.schema().entity_paths()), tags


def test_simulated_session_writes_a_twin_with_one_ellipsoid_per_tag(tmp_path):
    settings = settings_for_scene(Settings(), TINY)
    twin = Twin(settings, TINY, path=tmp_path / "t.rrd")
    ep = run_episode(TINY, Settings(), "random", 1, max_steps=2, listeners=[twin])
    twin.close()
    paths, tag_chunks = _entities(tmp_path / "t.rrd")
    for entity in ("/world/track", "/world/path", "/world/cloud", "/world/tags", "/world/truth",
                   "/world/antenna"):
        assert entity in paths
    batch = tag_chunks[-1].to_record_batch()
    centers = batch.column("Ellipsoids3D:centers").to_pylist()[-1]
    assert len(centers) == 2 and batch.column("step").to_pylist()[-1] == ep.result.steps
    labels = batch.column("Ellipsoids3D:labels").to_pylist()[-1]
    assert sorted(labels) == ["A1", "B2"]


def test_top_down_map_is_written(tmp_path):
    ep = run_episode(store_scene(), Settings(), "spiral", 0, max_steps=1)
    flown = np.array([p for e in ep.result.events for p in e.path])
    png = draw_map(tmp_path / "m.png", ep.settings, ep.result.estimates, flown, store_scene())
    assert png.read_bytes()[:4] == b"\x89PNG" and png.stat().st_size > 20_000


def _estimate(epc, x, converged=True):
    return TagEstimate(epc, (x, 1.0, 0.5), (0.2, 0.2, 0.4), 0.05, converged, 100, 100)


def test_inventory_round_trip_and_moved_flag(tmp_path):
    inv = Inventory(tmp_path / "inv.sqlite")
    run = inv.start_run("simulate", planner="random")
    inv.record(run, 0, [_estimate("A", 1.0), _estimate("B", 2.0, converged=False)])
    inv.record(run, 1, [_estimate("A", 1.0), _estimate("B", 2.0)])
    assert inv.finish_run(run, [_estimate("A", 1.0), _estimate("B", 2.0)]) == []
    run2 = inv.start_run("simulate")
    moved = inv.finish_run(run2, [_estimate("A", 1.05), _estimate("B", 2.6)])
    assert moved == ["B"]
    tags = {t.epc: t for t in inv.tags()}
    assert tags["B"].moved and not tags["A"].moved and tags["B"].x == pytest.approx(2.6)
    hist = inv.history("B")
    assert [h["step"] for h in hist] == [0, 1] and [h["converged"] for h in hist] == [0, 1]
    assert inv.export_csv(tmp_path / "e.csv") == 4
    inv.close()
    assert sqlite3.connect(tmp_path / "inv.sqlite").execute("PRAGMA journal_mode").fetchone()[0] == "wal"


def test_an_older_database_opens_and_a_newer_one_is_refused(tmp_path):
    old = tmp_path / "old.sqlite"
    db = sqlite3.connect(old)
    db.executescript(_SCHEMA_V1)
    db.execute("INSERT INTO meta VALUES ('schema_version', '1')")
    db.execute("INSERT INTO tags (epc, first_seen, last_seen) VALUES ('X', 1, 1)")
    db.commit()
    db.close()
    inv = Inventory(old)  # migrated to version 2: the region beside the thesis interval
    assert inv.schema_version == 2 and [t.epc for t in inv.tags()] == ["X"]
    columns = {r[1] for r in inv.db.execute("PRAGMA table_info(estimates)")}
    assert {"cx", "cy", "cz", "region_cx", "region_cy", "region_cz"} <= columns
    inv.close()
    db = sqlite3.connect(old)
    db.execute("UPDATE meta SET value='99'")
    db.commit()
    db.close()
    with pytest.raises(InputDataError, match="newer than this rlsar"):
        Inventory(old)


def test_two_simulated_runs_with_one_tag_moved_flag_exactly_that_tag(tmp_path, capsys):
    db = tmp_path / "inv.sqlite"
    write_scene(TINY, tmp_path / "a.json")
    moved = Scene((TINY.tags[0], SceneTag("B2", 0.8, 1.6, 0.2)))
    write_scene(moved, tmp_path / "b.json")
    for name in ("a", "b"):
        assert main(["simulate", "--scene", str(tmp_path / f"{name}.json"), "--planner", "greedy",
                     "--seed", "1", "--max-steps", "6", "--db", str(db), "--quiet",
                     "--json", str(tmp_path / f"{name}.out.json")]) == 0
    capsys.readouterr()
    assert main(["inventory", "list", "--db", str(db)]) == 0
    lines = capsys.readouterr().out.splitlines()
    flagged = [ln.split()[0] for ln in lines[1:] if "MOVED" in ln]
    assert flagged == ["B2"]


def test_ply_point_cloud_ascii_and_binary(tmp_path):
    pts = np.array([[0.0, 0.0, 0.0], [1.0, 2.0, 0.5]], dtype=np.float32)
    head = ("ply\nformat {}\nelement vertex 2\n"
            "property float x\nproperty float y\nproperty float z\nend_header\n")
    (tmp_path / "a.ply").write_text(head.format("ascii 1.0") + "0 0 0\n1 2 0.5\n")
    (tmp_path / "b.ply").write_bytes(head.format("binary_little_endian 1.0").encode() + pts.tobytes())
    for name in ("a.ply", "b.ply"):
        xyz, rgb = read_ply(tmp_path / name)
        np.testing.assert_allclose(xyz, pts)
        assert rgb is None
    (tmp_path / "c.ply").write_text("not a ply")
    with pytest.raises(InputDataError, match="not a PLY"):
        read_ply(tmp_path / "c.ply")


def _software_depth_camera(depth_m):
    rs = pytest.importorskip("pyrealsense2")
    w, h = 64, 48
    device = rs.software_device()
    sensor = device.add_sensor("Depth")
    intr = rs.intrinsics()
    intr.width, intr.height, intr.ppx, intr.ppy, intr.fx, intr.fy = w, h, w / 2, h / 2, 50.0, 50.0
    intr.model, intr.coeffs = rs.distortion.none, [0.0] * 5
    vs = rs.video_stream()
    vs.type, vs.width, vs.height, vs.fps, vs.bpp = rs.stream.depth, w, h, 30, 2
    vs.fmt, vs.intrinsics, vs.index, vs.uid = rs.format.z16, intr, 0, 1
    profile = sensor.add_video_stream(vs)
    sensor.add_read_only_option(rs.option.depth_units, 0.001)
    sync = rs.syncer()
    sensor.open(profile)
    sensor.start(sync)
    count = [0]

    def frames():
        f = rs.software_video_frame()
        f.pixels = np.full((h, w), int(depth_m * 1000), dtype=np.uint16)
        f.bpp, f.stride, f.timestamp = 2, w * 2, float(count[0])
        f.domain, f.frame_number = rs.timestamp_domain.hardware_clock, count[0]
        f.profile = profile.as_video_stream_profile()
        count[0] += 1
        sensor.on_video_frame(f)
        return sync.wait_for_frames(2000).get_depth_frame()

    return frames, (device, sensor, sync)


def test_depth_camera_cloud_is_placed_in_the_world_along_the_path():
    from rlsar.config import CameraConfig
    from rlsar.devices.camera import CloudAccumulator

    frames, _keep = _software_depth_camera(2.35)  # the floor, seen from 2.4 - 0.05 m
    cam = CloudAccumulator(CameraConfig(), 2.4, frames=frames)
    first = cam.capture((1.0, 1.0))
    np.testing.assert_allclose(first[:, 2], 0.0, atol=1e-3)
    centre = first.mean(axis=0)
    assert abs(centre[0] - 1.0) < 0.05 and abs(centre[1] - 1.1) < 0.05  # offset +0.1 m in y
    cam.capture((2.0, 1.0))
    assert cam.points[:, 0].max() > 2.5 and cam.points[:, 0].min() < 0.5  # grown along the path


def test_three_processes_opening_a_new_database_at_once_all_succeed(tmp_path):
    import subprocess
    import sys

    code = "import sys; from rlsar.inventory import Inventory; print(Inventory(sys.argv[1]).schema_version)"
    for attempt in range(4):
        db = tmp_path / f"new{attempt}.sqlite"
        procs = [subprocess.Popen([sys.executable, "-c", code, str(db)], stdout=subprocess.PIPE,
                                  stderr=subprocess.PIPE, text=True) for _ in range(3)]
        outs = [p.communicate(timeout=120) for p in procs]
        assert [p.returncode for p in procs] == [0, 0, 0], [err for _, err in outs]
        assert [out.strip() for out, _ in outs] == ["2", "2", "2"]


def test_a_writer_lock_held_too_long_is_one_line_and_the_session_goes_on(tmp_path, monkeypatch):
    import rlsar.inventory as inventory_module
    from rlsar.inventory import InventoryRecorder

    monkeypatch.setattr(inventory_module, "LOCK_WAIT_S", 0.3)
    db = tmp_path / "busy.sqlite"
    inv = Inventory(db)
    run = inv.start_run("simulate")
    holder = sqlite3.connect(db)
    holder.execute("BEGIN IMMEDIATE")  # another process writing, and not letting go
    estimate = TagEstimate("A", (1.0, 1.0, 0.5), (0.1, 0.1, 0.2), 0.05, True, 10, 10, (0.1, 0.1, 0.2))
    with pytest.raises(InputDataError, match="stayed busy for 0 s"):
        inv.record(run, 0, [estimate])
    recorder = InventoryRecorder(inv, run)
    event = type("Event", (), {"step": 1, "estimates": (estimate,)})()
    recorder(event)  # no exception: the session keeps its result
    assert recorder.error is not None and "busy" in recorder.error
    holder.rollback()
    holder.close()
    inv.close()


def test_a_damaged_meta_table_is_one_line(tmp_path):
    db = tmp_path / "damaged.sqlite"
    Inventory(db).close()
    con = sqlite3.connect(db)
    con.execute("UPDATE meta SET value='two' WHERE key='schema_version'")
    con.commit()
    con.close()
    with pytest.raises(InputDataError, match="meta table is damaged"):
        Inventory(db)


@pytest.fixture
def read_only_folder(tmp_path):
    """A folder and its files that this process cannot write: ``chattr +i`` as root, mode 0555 else."""
    import os
    import shutil
    import subprocess

    folder = tmp_path / "archive"
    folder.mkdir()

    def lock():
        files = [str(p) for p in folder.iterdir()]
        if os.geteuid() != 0:
            for f in files:
                os.chmod(f, 0o444)
            os.chmod(folder, 0o555)
            return
        if shutil.which("chattr") is None:
            pytest.skip("running as root without chattr: no way to make a file read-only to root")
        done = subprocess.run(["chattr", "+i", *files, str(folder)], capture_output=True)
        if done.returncode != 0:
            pytest.skip(f"this filesystem has no immutable flag ({done.stderr.decode().strip()})")

    yield folder, lock
    if os.geteuid() == 0:
        subprocess.run(["chattr", "-i", *map(str, folder.iterdir()), str(folder)], capture_output=True)
    else:
        os.chmod(folder, 0o755)


def test_a_read_only_inventory_can_be_listed_shown_and_exported(read_only_folder, capsys):
    folder, lock = read_only_folder
    db = folder / "inv.sqlite"
    inv = Inventory(db)
    run = inv.start_run("simulate")
    estimate = TagEstimate("A", (1.0, 1.0, 0.5), (0.1, 0.1, 0.2), 0.05, True, 10, 10, (0.1, 0.1, 0.2))
    inv.record(run, 0, [estimate])
    inv.finish_run(run, [estimate])
    inv.close()
    before = db.read_bytes()
    lock()  # a read-only mount, an archived copy: the folder and the file
    with pytest.raises(sqlite3.OperationalError):
        sqlite3.connect(db).execute("CREATE TABLE probe (x)")  # truly not writable, even by root
    for args in (["inventory", "list"], ["inventory", "show", "A"], ["inventory", "export", "--csv", "-"]):
        assert main([*args, "--db", str(db)]) == 0, args
    out = capsys.readouterr().out
    assert out.count("1.00") >= 3 and "run_id,epc" in out
    assert db.read_bytes() == before and sorted(p.name for p in folder.iterdir()) == ["inv.sqlite"]


def test_listing_a_missing_inventory_is_one_line_and_creates_nothing(tmp_path, capsys):
    db = tmp_path / "nowhere" / "inv.sqlite"
    assert main(["inventory", "list", "--db", str(db)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "no inventory here" in err and not db.parent.exists()
