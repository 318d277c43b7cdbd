import csv
import json

import numpy as np
import pytest

from rlsar.cli import main
from rlsar.config import Settings
from rlsar.errors import InputDataError
from rlsar.experiments.episode import run_episode
from rlsar.mapview import draw_map
from rlsar.records import FurnitureBox, Scene, SceneTag, write_scene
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
    assert "last heard" in lines[0] and all(" s ago" in ln or " min ago" in ln for ln in lines[1:])
    assert main(["inventory", "list", "--db", str(db), "--json", str(tmp_path / "tags.json")]) == 0
    tags = {t["epc"]: t for t in json.loads((tmp_path / "tags.json").read_text())["tags"]}
    assert set(tags) == {"A1", "B2"} and tags["B2"]["moved"] and not tags["A1"]["moved"]
    assert tags["B2"]["last_seen_iso"].endswith("Z") and tags["A1"]["x"] is not None
    assert main(["inventory", "export", "--stock", "--csv", str(tmp_path / "stock.csv"),
                 "--db", str(db)]) == 0
    with open(tmp_path / "stock.csv", newline="") as fh:
        stock = {row["epc"]: row for row in csv.DictReader(fh)}
    assert set(stock) == {"A1", "B2"} and stock["B2"]["state"] == "moved"
    assert stock["A1"]["state"] == "localized" and stock["A1"]["last_heard"].endswith("Z")
    assert abs(float(stock["B2"]["x"]) - 0.8) < 0.1  # where it is now, not where it was
    assert main(["inventory", "export", "--csv", str(tmp_path / "none.csv"), "--track", "aisle-9",
                 "--db", str(db)]) == 0
    assert (tmp_path / "none.csv").read_text().count("\n") == 1  # the header: no run on that track


def test_a_listed_tag_says_what_it_is_and_when_it_was_last_heard(tmp_path, capsys):
    from rlsar.cli.inventory import ago

    db = tmp_path / "inv.sqlite"
    write_scene(Scene(TINY.tags, furniture=TINY.furniture, extra={"items": {"A1": "blue mug, 6 pack"}}),
                tmp_path / "s.json")
    assert main(["simulate", "--scene", str(tmp_path / "s.json"), "--planner", "spiral",
                 "--max-steps", "0", "--db", str(db), "--quiet", "--json", "-"]) == 0
    capsys.readouterr()
    assert main(["inventory", "list", "--db", str(db)]) == 0
    out = capsys.readouterr().out
    assert "blue mug, 6 pack" in out.splitlines()[1] and out.splitlines()[1].startswith("A1")
    assert (ago(0.0, 40.0), ago(0.0, 3 * 3600 + 5), ago(0.0, 2 * 86400), ago(None, 1.0)) == \
        ("40 s ago", "3 h ago", "2 d ago", "never")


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
    rs = pytest.importorskip("pyrealsense2", exc_type=ImportError,  # no libusb: skip, not fail
                             reason="pyrealsense2 needs Debian's libusb-1.0-0")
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


