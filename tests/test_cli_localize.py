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
    assert set(a) == {"epc", "x", "y", "z", "cx", "cy", "cz", "dop", "region", "converged", "reads"}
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
