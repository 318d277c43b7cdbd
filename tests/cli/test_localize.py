import json
import subprocess
import sys

import pytest

from rlsar.cli import main
from rlsar.records import write_feedback, write_reads
from tests.synthetic import path_log

TRUTH = {"E2000017221101441890A001": (1.2, 0.8, 0.6), "E2000017221101441890A002": (2.0, 1.2, 1.0)}


@pytest.fixture
def logs(tmp_path):
    log = path_log(TRUTH, distance_noise_m=0.015)
    write_reads(log.reads, tmp_path / "measurements.csv")
    write_feedback(log.feedback, tmp_path / "feedback.csv")
    return tmp_path


def test_localize_writes_spec_json(logs):
    out = logs / "out.json"
    rc = main(["localize", "-m", str(logs / "measurements.csv"), "-f", str(logs / "feedback.csv"),
               "--targets", "E2000017221101441890A001,NEVERSEEN", "--json", str(out)])
    assert rc == 0
    data = json.loads(out.read_text())
    tags = {t["epc"]: t for t in data["tags"]}
    assert set(tags) == {"E2000017221101441890A001", "NEVERSEEN"}
    a = tags["E2000017221101441890A001"]
    assert set(a) == {"epc", "x", "y", "z", "cx", "cy", "cz", "dop", "region", "converged", "reads",
                      "combine"}
    assert a["combine"] == "clusters"  # the thesis' preprocessing, the default of localize
    assert abs(a["x"] - 1.2) < 0.15 and abs(a["y"] - 0.8) < 0.15
    region = a["region"]  # the box that holds the tag, around the estimate
    assert set(region) == {"cx", "cy", "cz"}
    assert abs(a["x"] - 1.2) <= region["cx"] / 2 and abs(a["y"] - 0.8) <= region["cy"] / 2
    assert tags["NEVERSEEN"]["region"] == {"cx": None, "cy": None, "cz": None}
    assert tags["NEVERSEEN"]["x"] is None and tags["NEVERSEEN"]["converged"] is False
    assert data["unplaced_reads"] == 0


def _run(args):
    return subprocess.run([sys.executable, "-m", "rlsar.cli", *args], capture_output=True,
                          text=True, check=False)


def _bad(logs, name, text):
    p = logs / name
    p.write_text(text)
    return p


@pytest.mark.parametrize(
    ("which", "text", "needle"),
    [
        ("m", "t,epc,rssi_dbm,phase_rad\n1,E,-50,1\n", "missing column frequency_hz"),
        ("m", "t,epc,rssi_dbm,phase_rad,frequency_hz\n1,E,-50,x,9e8\n", "row 1 (line 2)"),
        ("m", "t,epc,rssi_dbm,phase_rad,frequency_hz\n1,E,nan,1,9e8\n", "rssi_dbm"),
        ("m", 't,epc,rssi_dbm,phase_rad,frequency_hz\n1,"",-50,1,9e8\n', "epc is empty"),
        ("f", "t,x,y\n1,0,0\n", "at least 2 rows"),
        ("f", "t,x,y\n2,0,0\n1,0,0\n", "time goes backwards"),
        ("c", "[grid]\ndx = 0\n", "grid.dx"),
        ("m", "t,epc,rssi_dbm,phase_rad,frequency_hz\n1,E,-50,1,9e8\n2," + "A" * 300 + ",-50,1,9e8\n",
         "row 2 (line 3): epc has 300 characters"),
        ("m", "t,epc,rssi_dbm,phase_rad,frequency_hz\n5000000000,E,-50,1,9e8\n",
         "no read lies within the feedback's time span"),
    ],
)
def test_bad_input_exits_2_with_one_line(logs, which, text, needle):
    m, f, c = logs / "measurements.csv", logs / "feedback.csv", []
    if which == "m":
        m = _bad(logs, "bad_m.csv", text)
    elif which == "f":
        f = _bad(logs, "bad_f.csv", text)
    else:
        c = ["--config", str(_bad(logs, "bad.toml", text))]
    out = logs / "never.json"
    proc = _run(["localize", "-m", str(m), "-f", str(f), *c, "--json", str(out)])
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0] and "Traceback" not in proc.stderr
    assert not out.exists()


def test_usage_error_is_one_line(logs):
    proc = _run(["localize", "-m", str(logs / "measurements.csv")])
    assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1
    assert "--feedback" in proc.stderr


def test_a_ten_thousand_character_epc_is_refused_before_it_costs_memory(logs):
    rows = ["t,epc,rssi_dbm,phase_rad,frequency_hz"]
    rows += [f"{i},E2,-50,1,9e8" for i in range(50_000)]
    rows[1000] = "1000," + "F" * 10_000 + ",-50,1,9e8"
    m = _bad(logs, "hostile.csv", "\n".join(rows) + "\n")
    proc = subprocess.run([sys.executable, "-c",
                           "import sys; from rlsar.cli import main; rc = main(sys.argv[1:]); "
                           "print(next(line.split()[1] for line in open('/proc/self/status') "
                           "if line.startswith('VmHWM'))); sys.exit(rc)",
                           "localize", "-m", str(m), "-f", str(logs / "feedback.csv"), "--no-db",
                           "--json", str(logs / "o.json")], capture_output=True, text=True)
    assert proc.returncode == 2 and "row 1000 (line 1001): epc has 10000 characters" in proc.stderr
    # [KiB] the child's own peak resident size (VmHWM: since its exec; ru_maxrss would keep the
    # forking parent's peak); a fixed-width copy would take 50,000 x 40 kB = 2 GB
    assert int(proc.stdout.strip()) < 1_000_000


def test_exact_repeats_of_reads_count_once(logs):
    from rlsar.records import read_reads

    reads = read_reads(logs / "measurements.csv")
    doubled = logs / "doubled.csv"
    text = (logs / "measurements.csv").read_text()
    doubled.write_text(text + "".join(text.splitlines(keepends=True)[1:]))  # every row again
    outs = []
    for m in (logs / "measurements.csv", doubled):
        out = logs / f"{m.stem}.json"
        proc = _run(["localize", "-m", str(m), "-f", str(logs / "feedback.csv"), "--no-db",
                     "--json", str(out)])
        assert proc.returncode == 0, proc.stderr
        outs.append(json.loads(out.read_text()))
    assert f"dropped {len(reads)} exact repeats" in proc.stderr
    assert outs[0] == outs[1]  # the same DoP, not one shrunk by 1/sqrt(2)


def test_replay_of_a_folder_cut_off_mid_write_keeps_every_complete_row(logs):
    folder = logs / "rec"
    folder.mkdir()
    whole = (logs / "measurements.csv").read_bytes()
    (folder / "measurements.csv").write_bytes(whole[:-12])  # a crash in the middle of the last row
    (folder / "feedback.csv").write_bytes((logs / "feedback.csv").read_bytes())
    out = logs / "replay.json"
    proc = _run(["replay", str(folder), "--no-db", "--json", str(out)])
    assert proc.returncode == 0, proc.stderr
    assert "measurements.csv: its last line was cut off mid-write" in proc.stderr
    complete_rows = whole.count(b"\n") - 2  # the header and the cut row are not reads
    reads = sum(t["reads"] for t in json.loads(out.read_text())["tags"])
    assert reads == complete_rows



@pytest.mark.parametrize(("scale", "shift", "needle"), [
    (1000.0, 0.0, "positions in mm instead of m"),  # every estimate was null
    (1.0, 5.0, "more than 1 m outside the track"),  # a tag "converged" at a region corner
])
def test_feedback_in_millimetres_or_off_the_track_is_refused_naming_the_file_and_row(
        tmp_path, capsys, scale, shift, needle):
    from rlsar.cli import main
    from rlsar.records import Feedback, write_feedback, write_reads
    from tests.synthetic import path_log

    log = path_log({"A1": (1.2, 0.8, 0.5)})
    write_reads(log.reads, tmp_path / "m.csv")
    fb = log.feedback
    write_feedback(Feedback.from_columns(fb.t, fb.x * scale + shift, fb.y * scale),
                   tmp_path / "f.csv")
    code = main(["localize", "-m", str(tmp_path / "m.csv"), "-f", str(tmp_path / "f.csv"),
                 "--json", str(tmp_path / "out.json"), "--no-db"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and not (tmp_path / "out.json").exists()
    assert f"{tmp_path / 'f.csv'}: row " in err[0] and needle in err[0]
