import math
import re

import numpy as np
import pytest

from rlsar.errors import InputDataError
from rlsar.records import (
    FurnitureBox,
    Move,
    Reads,
    read_feedback,
    read_reads,
    read_scene,
    read_trajectory,
    scene_from_dict,
    write_feedback,
    write_reads,
    write_scene,
    write_trajectory,
)
from tests.synthetic import path_log

HEADER = "t,epc,rssi_dbm,phase_rad,frequency_hz\n"
GOOD = "1.0,E200A1,-55.0,1.0,915e6\n"


@pytest.mark.parametrize("suffix", [".csv", ".parquet"])
def test_round_trip(tmp_path, suffix):
    log = path_log({"E2001": (1.0, 1.0, 0.5), "0042": (2.0, 1.0, 0.2)})
    write_reads(log.reads, tmp_path / f"m{suffix}")
    write_feedback(log.feedback, tmp_path / f"f{suffix}")
    reads = read_reads(tmp_path / f"m{suffix}")
    fb = read_feedback(tmp_path / f"f{suffix}")
    for col in ("t", "rssi_dbm", "phase_rad", "frequency_hz", "antenna"):
        np.testing.assert_array_equal(getattr(reads, col), getattr(log.reads, col))
    assert reads.epc.tolist() == log.reads.epc.tolist()  # "0042" stays text
    np.testing.assert_array_equal(fb.x, log.feedback.x)


def _write(tmp_path, text, name="m.csv"):
    p = tmp_path / name
    p.write_text(text)
    return p


@pytest.mark.parametrize(
    ("body", "needle"),
    [
        ("t,epc,rssi_dbm,phase_rad\n1,E1,-50,1\n", "missing column frequency_hz"),
        (HEADER + GOOD + "2.0,E200A1,-55.0,abc,915e6\n", "row 2 (line 3): phase_rad is not a number"),
        (HEADER + GOOD + GOOD + "3.0,E200A1,nan,1.0,915e6\n", "row 3 (line 4): rssi_dbm is not a finite"),
        (HEADER + GOOD + '2.0,"",-55.0,1.0,915e6\n', "row 2 (line 3): epc is empty"),
        (HEADER + GOOD + "2.0,E1,-55.0,,915e6\n", "row 2 (line 3): phase_rad is not a number"),
        (HEADER + "1.0,E1,-55.0,7.0,915e6\n", "row 1 (line 2): phase_rad 7.0 is outside"),
        (HEADER + "1.0,E1,-55.0,1.0,-5\n", "row 1 (line 2): frequency_hz"),
    ],
)
def test_bad_measurements_name_file_and_row(tmp_path, body, needle):
    p = _write(tmp_path, body)
    with pytest.raises(InputDataError) as info:
        read_reads(p)
    msg = str(info.value)
    assert needle in msg and str(p) in msg and "\n" not in msg


def test_bad_feedback(tmp_path):
    p = _write(tmp_path, "t,x,y\n1.0,0.5,0.5\n", "f.csv")
    with pytest.raises(InputDataError, match="at least 2 rows"):
        read_feedback(p)
    p = _write(tmp_path, "t,x,y\n1.0,0.5,0.5\n2.0,0.6,0.5\n1.5,0.7,0.5\n", "f.csv")
    with pytest.raises(InputDataError, match=r"row 3 \(line 4\): time goes backwards"):
        read_feedback(p)
    with pytest.raises(InputDataError, match="file not found"):
        read_feedback(tmp_path / "nope.csv")


def test_parquet_nan_names_row(tmp_path):
    reads = Reads.from_columns([1.0, 2.0], ["A", "B"], [-50.0, math.nan], [1.0, 1.0], [915e6] * 2)
    write_reads(reads, tmp_path / "m.parquet")
    with pytest.raises(InputDataError, match="row 2: rssi_dbm"):
        read_reads(tmp_path / "m.parquet")


def test_trajectory_and_scene_round_trip(tmp_path):
    moves = [Move(0.5, 0.5, 1000.0, True), Move(1.0, 0.5, 2000.0, False)]
    write_trajectory(moves, tmp_path / "t.json")
    assert read_trajectory(tmp_path / "t.json") == moves
    scene = scene_from_dict({"track": {"x": [0, 3], "y": [0, 2], "antenna_z": 2.4},
                             "tags": [{"epc": "A", "x": 1, "y": 1, "z": 0.5, "los": False}],
                             "furniture": [{"kind": "shelf", "x": [0, 1], "y": [1, 2], "z": [0, 1.5],
                                            "levels": [0, 0.75, 1.5]}], "name": "tiny"})
    write_scene(scene, tmp_path / "s.json")
    again = read_scene(tmp_path / "s.json")
    assert again == scene and again.tags[0].los is False and again.extra == {"name": "tiny"}
    assert again.furniture == (FurnitureBox((0.0, 1.0), (1.0, 2.0), (0.0, 1.5), "shelf", "",
                                            (0.0, 0.75, 1.5)),)


@pytest.mark.parametrize("furniture, message", [
    ({"kind": "shelf"}, "furniture 1: missing key x"),
    ([{"x": [0, 1], "y": [0, 1], "z": [1, 0]}], "furniture 1.z: 0.0 is below 1.0"),
    ([{"x": [0, 1], "y": [0, 1], "z": [0, 1], "levels": ["a"]}], "levels must be a finite number"),
])
def test_bad_furniture_is_named(furniture, message):
    data = {"tags": [{"epc": "A", "x": 1, "y": 1, "z": 0.5}],
            "furniture": furniture if isinstance(furniture, list) else [furniture]}
    with pytest.raises(InputDataError, match=re.escape(message)):
        scene_from_dict(data, "s.json")


@pytest.mark.parametrize(
    ("data", "needle"),
    [
        ({"tags": [{"epc": "A", "x": 1, "y": 1}]}, "tag 1: missing key z"),
        ({"tags": [{"epc": "", "x": 1, "y": 1, "z": 1}]}, "tag 1: epc"),
        ({"tags": [{"epc": "A", "x": 1, "y": 1, "z": 1}, {"epc": "A", "x": 1, "y": 1, "z": 1}]},
         "tag 2: epc A appears twice"),
        ({"tags": [{"epc": "A", "x": "a", "y": 1, "z": 1}]}, "tag 1: x must be"),
        ({"tags": [], "track": {"x": [3, 0]}}, "track.x"),
        ({"tags": [{"epc": "A", "x": 1e300, "y": 1, "z": 1}]},
         r"tag 1: x = 1e\+300 m is beyond ±10000 m"),
        ({"tags": [{"epc": "A", "x": 10**400, "y": 1, "z": 1}]},
         "tag 1: x must be a finite number, got an integer of about 401 digits$"),
        ({"tags": [], "region": {"x": [0, 1e300]}}, r"region: x = 1e\+300 m is beyond"),
        ({"tags": [], "track": {"antenna_z": 1e300}}, "track: antenna_z = 1e.300 m is beyond"),
        ({"tags": [], "furniture": [{"x": [0, 1e300], "y": [0, 1], "z": [0, 1]}]},
         "furniture 1: x = 1e.300 m is beyond"),
        ({"tags": [], "trak": {"x": [0, 3]}}, "key 'trak' is not a scene key: did you mean 'track'?"),
        ({"tags": [{"epc": "A", "x": 1, "y": 1, "z": 0.5, "Z": 0.7}]},
         "tag 1: key 'Z' is not a scene key: did you mean 'z'?"),
        ({"tags": [], "track": {"antena_z": 2.4}}, "track: key 'antena_z' .* did you mean 'antenna_z'"),
        ({"tags": [], "furniture": [{"kind": "shlef", "x": [0, 1], "y": [0, 1], "z": [0, 1]}]},
         "furniture 1: kind 'shlef' is not a furniture kind \\(known: shelf, rack, sofa"),
    ],
)
def test_bad_scene(data, needle):
    with pytest.raises(InputDataError, match=needle):
        scene_from_dict(data, "s.json")


def test_bad_trajectory(tmp_path):
    p = _write(tmp_path, '[{"x": 1, "y": 1}, {"x": 1, "y": 1, "speed_mm_min": -3}]', "t.json")
    with pytest.raises(InputDataError, match="move 2: speed_mm_min must be positive"):
        read_trajectory(p)


def test_a_scene_file_with_an_unreadable_number_is_one_line(tmp_path):
    """Python refuses to read an integer of over 4,300 digits (a ValueError, not a JSON error)."""
    path = tmp_path / "s.json"
    path.write_text('{"tags": [{"epc": "A", "x": 1, "y": 1, "z": ' + "9" * 5000 + "}]}")
    with pytest.raises(InputDataError, match=r"s.json: not a usable scene file \(a number too long"):
        read_scene(path)


def test_a_scene_whose_region_is_too_big_for_the_budget_is_named_by_its_file():
    from rlsar.config import Settings
    from rlsar.sim.scene import settings_for_scene

    scene = scene_from_dict({"tags": [], "region": {"x": [0, 9000], "y": [0, 9000]}}, "big.json")
    with pytest.raises(InputDataError, match=r"^big.json: with this scene's track and region, grid"
                                             r".dx, dy, dz over the region: 72,901,620,009 voxels"):
        settings_for_scene(Settings(), scene)


def test_extra_scene_keys_that_are_no_typo_are_kept():
    scene = scene_from_dict({"tags": [{"epc": "A", "x": 1, "y": 1, "z": 0.5}], "reflectors": [1],
                             "materials": {"floor": "tile"}}, "s.json")
    assert scene.extra == {"reflectors": [1], "materials": {"floor": "tile"}}


def test_json_written_to_dev_null_leaves_the_device_a_device():
    """What tests/planning/test_hindsight.py once did to every CI machine (run as root)."""
    import os
    import stat

    from rlsar.records import write_json

    write_json({"steps": 3}, "/dev/null")
    assert stat.S_ISCHR(os.stat("/dev/null").st_mode)


def test_json_written_to_a_pipe_goes_through_it_and_the_pipe_stays_a_pipe(tmp_path):
    """``--json /dev/null`` as root must not swap the device for a regular file; a FIFO shows
    the same without touching /dev: the text arrives through it and the FIFO is still there."""
    import os
    import stat
    import threading

    from rlsar.records import write_json

    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    got = []
    reader = threading.Thread(target=lambda: got.append(fifo.read_text()), daemon=True)
    reader.start()
    write_json({"steps": 3}, fifo)
    reader.join(timeout=10)
    assert got and '"steps": 3' in got[0]
    assert stat.S_ISFIFO(os.stat(fifo).st_mode)
    assert [p.name for p in tmp_path.iterdir()] == ["pipe"]  # no temporary file left beside it


def test_epcs_are_trimmed_and_a_bad_one_named_by_its_row_past_the_first_block(tmp_path):
    """A CSV file of several parse blocks: EPCs come back trimmed, and a bad one's row is exact."""
    rows = [f"{i},{' E2 ' if i % 3 else 'A1'},-50,1.0,915e6" for i in range(120_000)]  # ~3 MB
    path = tmp_path / "m.csv"
    path.write_text(HEADER + "\n".join(rows) + "\n")
    reads = read_reads(path)
    assert reads.epc.tolist()[:4] == ["A1", "E2", "E2", "A1"] and len(reads) == 120_000
    assert sorted(set(reads.epc.tolist())) == ["A1", "E2"]
    np.testing.assert_array_equal(reads.t, np.arange(120_000.0))
    rows[100_000] = "100000,  ,-50,1.0,915e6"
    path.write_text(HEADER + "\n".join(rows) + "\n")
    with pytest.raises(InputDataError, match=r"row 100001 \(line 100002\): epc is empty"):
        read_reads(path)
    rows[100_000] = "100000,E2,-50,1.0,915e6"
    rows[90_000] = "90000,E2,-50,1.0,"
    path.write_text(HEADER + "\n".join(rows) + "\n")
    with pytest.raises(InputDataError, match=r"row 90001 \(line 90002\): frequency_hz is not a number"):
        read_reads(path)


def test_a_frequency_in_mhz_is_refused_naming_the_row_and_the_unit(tmp_path):
    path = tmp_path / "measurements.csv"
    path.write_text("t,epc,rssi_dbm,phase_rad,frequency_hz\n0.0,A1,-50,1.0,915000000\n"
                    "0.1,A1,-50,1.1,915\n")
    with pytest.raises(InputDataError, match=r"row 2 .*frequency_hz 915.0 is outside UHF RFID's "
                                             r"840–960 MHz \(in MHz\? write Hz, 915e6\)"):
        read_reads(path)


def test_repeated_rows_are_dropped_whatever_their_order_and_distinct_ones_kept():
    rng = np.random.default_rng(0)
    n = 1000
    reads = Reads.from_columns(np.round(rng.uniform(0, 10, n), 2),  # many rows share a time
                               rng.choice(np.array(["A", "B", "C"]), n),
                               np.round(rng.uniform(-60, -50, n)), np.round(rng.uniform(0, 3, n), 1),
                               np.full(n, 915e6))
    both = Reads.concat([reads, reads.take(rng.choice(n, 50))])
    out, dropped = both.drop_duplicates()
    seen, keep = set(), []
    for row in zip(both.t, both.epc, both.rssi_dbm, both.phase_rad, both.frequency_hz,
                   both.antenna, strict=True):
        keep.append(row not in seen)
        seen.add(row)
    keep = np.array(keep)
    assert dropped == int((~keep).sum()) >= 50
    np.testing.assert_array_equal(out.t, both.t[keep])
    np.testing.assert_array_equal(out.epc, both.epc[keep])
    unique_times = Reads.from_columns(np.arange(5.0), np.full(5, "A"), np.zeros(5), np.zeros(5),
                                      np.full(5, 915e6))
    same, none = unique_times.drop_duplicates()
    assert same is unique_times and none == 0


def test_a_full_disk_is_one_line_and_leaves_the_old_file_and_no_temporary(tmp_path, monkeypatch):
    import errno
    import os

    import rlsar.records.files as files
    from rlsar.records import write_json

    target = tmp_path / "out.json"
    target.write_text('{"old": true}\n')

    def full(src, dst):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(files.os, "replace", full)
    with pytest.raises(InputDataError, match=r"out.json: cannot write it \(the disk is full\)"):
        write_json({"new": True}, target)
    assert target.read_text() == '{"old": true}\n' and sorted(tmp_path.iterdir()) == [target]
