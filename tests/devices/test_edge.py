import json
import socket
import subprocess
import sys
import time

import pytest

from rlsar.devices.edge import EdgeAgent
from rlsar.devices.edge_client import EdgeScanner
from rlsar.devices.edge_keys import make_keys
from rlsar.errors import LinkError
from rlsar.records import Scene, SceneTag, read_reads, write_scene

FAST = """
[track]
speed_mm_min = 6000
[sim]
read_rate_hz = 2000
"""
SCENE = Scene((SceneTag("A1", 1.2, 0.8, 0.6), SceneTag("B2", 2.0, 1.3, 0.2)))


def _port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _cli(*args):
    return [sys.executable, "-m", "rlsar.cli", *args]


@pytest.fixture
def setup(tmp_path):
    (tmp_path / "fast.toml").write_text(FAST)
    write_scene(SCENE, tmp_path / "scene.json")
    return tmp_path


def _start_edge(tmp, port, *extra):
    proc = subprocess.Popen(
        _cli("edge", "--track", "emulator?scale=10", "--reader", "sim", "--scene",
             str(tmp / "scene.json"), "--config", str(tmp / "fast.toml"),
             "--bind", f"tcp://127.0.0.1:{port}", *extra),
        stderr=subprocess.PIPE, text=True)
    line = proc.stderr.readline()
    assert "serving" in line, line
    return proc


@pytest.mark.slow  # over 5 s
def test_run_against_an_edge_on_loopback_localizes(setup):
    port = _port()
    edge = _start_edge(setup, port)
    try:
        out = setup / "out.json"
        proc = subprocess.run(
            _cli("run", "--edge", f"tcp://127.0.0.1:{port}", "--scene", str(setup / "scene.json"),
                 "--config", str(setup / "fast.toml"), "--max-steps", "2", "--planner", "spiral",
                 "--record", str(setup / "rec"), "--json", str(out), "--no-db"),
            capture_output=True, text=True, timeout=120)
        assert proc.returncode == 0, proc.stderr
        data = json.loads(out.read_text())
        assert data["steps"] <= 2 and data["total_distance_m"] > 6.0
        lines = proc.stderr.strip().splitlines()  # what it is about to fly, then a line per scan
        assert lines[0].startswith("rlsar: tau_init: ") and "6.71 m to fly, about 1 min 07 s" in lines[0]
        assert lines[0].endswith("at 6000 mm/min (the first result comes when it ends)"), lines[0]
        scans = [ln for ln in lines if " elapsed " in ln]
        assert len(scans) == 1 + data["steps"] and "converged" in scans[0], lines
        quiet = subprocess.run(
            _cli("run", "--edge", f"tcp://127.0.0.1:{port}", "--scene", str(setup / "scene.json"),
                 "--config", str(setup / "fast.toml"), "--max-steps", "0", "--planner", "spiral",
                 "--json", str(setup / "quiet.json"), "--no-db", "--quiet"),
            capture_output=True, text=True, timeout=120)
        assert quiet.returncode == 0 and quiet.stderr == "", quiet.stderr
        for tag in data["tags"]:
            assert tag["error_m"] is not None and tag["error_m"] < 0.35, tag
        assert len(read_reads(setup / "rec" / "measurements.csv")) > 1000
    finally:
        edge.kill()
        edge.wait()
        edge.stderr.close()


@pytest.mark.slow  # over 5 s
def test_killing_the_edge_mid_scan_ends_run_with_one_line_and_reads_on_disk(setup):
    port = _port()
    edge = _start_edge(setup, port)
    run = subprocess.Popen(
        _cli("run", "--edge", f"tcp://127.0.0.1:{port}", "--scene", str(setup / "scene.json"),
             "--config", str(setup / "fast.toml"), "--timeout", "2", "--record",
             str(setup / "rec"), "--json", str(setup / "never.json"), "--db",
             str(setup / "inventory.sqlite")),
        stderr=subprocess.PIPE, text=True)
    time.sleep(3.0)  # inside tau_init (about 6 s)
    edge.kill()
    edge.wait()
    edge.stderr.close()
    _, err = run.communicate(timeout=60)
    assert run.returncode == 2
    lines = [ln for ln in err.strip().splitlines() if ln.startswith("rlsar: error")]
    assert len(lines) == 1 and "silent" in lines[0] and "Traceback" not in err
    assert len(read_reads(setup / "rec" / "measurements.csv")) > 0
    assert not (setup / "never.json").exists()
    from rlsar.inventory import Inventory

    inv = Inventory(setup / "inventory.sqlite", readonly=True)
    (record,) = inv.runs()  # ended, and said so: not a run that flew its course
    inv.close()
    assert record["finished_at"] is not None and "silent" in record["aborted"]


class _Still:
    position = (0.5, 0.5)

    def scan(self, moves, stop_if=None):  # pragma: no cover - never reached by a refused client
        raise AssertionError


def test_a_client_without_the_right_curve_key_is_refused(tmp_path):
    keys = tmp_path / "keys"
    make_keys(keys)
    port = _port()
    agent = EdgeAgent(_Still(), f"tcp://127.0.0.1:{port}", keys=keys)
    import threading

    thread = threading.Thread(target=agent.serve, daemon=True)
    thread.start()
    try:
        good = EdgeScanner(f"tcp://127.0.0.1:{port}", keys=keys, timeout_s=3)
        assert good.position == (0.5, 0.5)
        good.close()
        stranger_keys = tmp_path / "stranger"
        make_keys(stranger_keys)
        import shutil

        shutil.copy(keys / "server.key", stranger_keys / "server.key")  # knows the edge, not known
        for k in (stranger_keys, None):
            with pytest.raises(LinkError, match="authentication"):
                EdgeScanner(f"tcp://127.0.0.1:{port}", keys=k, timeout_s=1)
    finally:
        agent.close()


def test_binding_beyond_loopback_needs_keys():
    with pytest.raises(LinkError, match="needs CurveZMQ keys"):
        EdgeAgent(_Still(), "tcp://0.0.0.0:5599")


@pytest.mark.slow  # over 5 s
def test_run_with_local_devices_then_replay_the_recording(setup):
    out, rec = setup / "local.json", setup / "rec"
    proc = subprocess.run(
        _cli("run", "--track", "emulator?scale=10", "--reader", "sim", "--scene",
             str(setup / "scene.json"), "--config", str(setup / "fast.toml"), "--max-steps", "1",
             "--record", str(rec), "--json", str(out), "--no-db"),
        capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    live = {t["epc"]: t for t in json.loads(out.read_text())["tags"]}
    replayed = setup / "replay.json"
    proc = subprocess.run(_cli("replay", str(rec), "--config", str(setup / "fast.toml"),
                               "--targets", "A1,B2", "--json", str(replayed), "--no-db"),
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    again = {t["epc"]: t for t in json.loads(replayed.read_text())["tags"]}
    for epc in ("A1", "B2"):
        assert again[epc]["x"] is not None
        assert abs(again[epc]["x"] - live[epc]["truth"]["x"]) < 0.3


def _one_line_error(proc, *needles):
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("rlsar: error:"), proc.stderr
    assert "Traceback" not in proc.stderr
    for needle in needles:
        assert needle in lines[0], lines[0]


def test_keys_are_owner_only_and_never_overwritten_without_force(tmp_path):
    import stat

    keys = tmp_path / "keys"
    made = subprocess.run(_cli("keys", str(keys)), capture_output=True, text=True)
    assert made.returncode == 0, made.stderr
    assert stat.S_IMODE(keys.stat().st_mode) == 0o700
    for name in ("server.key_secret", "client.key_secret"):
        assert stat.S_IMODE((keys / name).stat().st_mode) == 0o600, name
    before = (keys / "server.key_secret").read_bytes()
    again = subprocess.run(_cli("keys", str(keys)), capture_output=True, text=True)
    _one_line_error(again, "holds keys already", "--force")
    assert (keys / "server.key_secret").read_bytes() == before
    forced = subprocess.run(_cli("keys", str(keys), "--force"), capture_output=True, text=True)
    assert forced.returncode == 0 and (keys / "server.key_secret").read_bytes() != before


def test_keys_refuse_a_file_and_an_unwritable_parent_in_one_line(tmp_path):
    (tmp_path / "a-file").write_text("")
    onto_a_file = subprocess.run(_cli("keys", str(tmp_path / "a-file")), capture_output=True, text=True)
    _one_line_error(onto_a_file, "a-file: is a file, not a folder")
    under_a_file = subprocess.run(_cli("keys", str(tmp_path / "a-file" / "keys")), capture_output=True,
                                  text=True)
    _one_line_error(under_a_file, "cannot write the keys there (Not a directory)")


def test_keys_say_so_when_they_tighten_an_existing_folder(tmp_path):
    import stat

    shared = tmp_path / "shared"
    shared.mkdir()
    shared.chmod(0o755)
    made = subprocess.run(_cli("keys", str(shared)), capture_output=True, text=True)
    assert made.returncode == 0, made.stderr
    assert f"rlsar: {shared}: mode 755 changed to 700 (it holds secret keys)" in made.stderr
    assert stat.S_IMODE(shared.stat().st_mode) == 0o700
    private = tmp_path / "private"
    private.mkdir(mode=0o700)
    quiet = subprocess.run(_cli("keys", str(private)), capture_output=True, text=True)
    assert quiet.returncode == 0 and "mode" not in quiet.stderr


def test_a_missing_key_folder_is_one_line_for_edge_and_run(tmp_path):
    missing = tmp_path / "nokeys"
    run = subprocess.run(_cli("run", "--edge", f"tcp://127.0.0.1:{_port()}", "--keys", str(missing),
                              "--json", str(tmp_path / "o.json")), capture_output=True, text=True)
    _one_line_error(run, "client.key_secret", "not found", "rlsar keys")
    edge = subprocess.run(_cli("edge", "--track", "emulator", "--reader", "sim", "--scene", "store",
                               "--bind", f"tcp://127.0.0.1:{_port()}", "--keys", str(missing)),
                          capture_output=True, text=True, timeout=60)
    _one_line_error(edge, "server.key_secret", "not found")


def test_the_edge_flies_within_the_configured_track_not_the_scene(tmp_path):
    import zmq

    (tmp_path / "small.toml").write_text("[track]\nx = [0.0, 1.0]\ny = [0.0, 1.0]\n")
    port = _port()
    proc = subprocess.Popen(
        _cli("edge", "--track", "emulator?scale=10", "--reader", "sim", "--scene", "store",
             "--config", str(tmp_path / "small.toml"), "--bind", f"tcp://127.0.0.1:{port}"),
        stderr=subprocess.PIPE, text=True)
    try:
        assert "serving" in proc.stderr.readline()
        sock = zmq.Context.instance().socket(zmq.DEALER)
        sock.setsockopt(zmq.RCVTIMEO, 5000)
        sock.setsockopt(zmq.LINGER, 0)
        sock.connect(f"tcp://127.0.0.1:{port}")
        sock.send(json.dumps({"v": 2, "type": "hello"}).encode())
        assert json.loads(sock.recv())["track"] == {"x": [0.0, 1.0], "y": [0.0, 1.0],
                                                    "min_speed_mm_min": 10.0}
        sock.send(json.dumps({"v": 2, "type": "scan", "trajectory": [{"x": 2.5, "y": 1.5}]}).encode())
        reply = json.loads(sock.recv())
        assert reply["type"] == "error" and "outside the track's x [0.0, 1.0]" in reply["message"]
        sock.close()
    finally:
        proc.kill()
        proc.wait()
        proc.stderr.close()
