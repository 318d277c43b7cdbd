"""The rig never moves alone, and says why it stopped: the edge's lease and its faults.

Each scenario runs the real commands (``rlsar edge`` and ``rlsar run``) as processes, on the
real grbl firmware and on the emulator, and watches the carriage from outside the serial link:
grbl-sim's own step log, or the emulator's position.
"""

import json
import os
import signal
import socket
import subprocess
import sys
import time

import pytest

from rlsar.config import TrackConfig
from rlsar.devices.grbl import GrblTrack
from rlsar.devices.grbl_emulator import GrblEmulator
from rlsar.devices.lease import Lease
from tests.devices.firmware import Board, SteppedBoard

LEASE_S = 3.0
# a 0.2 m track: tau_init is a 0.1 m square 0.05 m inside it, 0.4 m at 480 mm/min (about 50 s)
SMALL = f"""
[track]
x = [0.0, 0.2]
y = [0.0, 0.2]
speed_mm_min = 480.0
stall_s = 30.0
[region]
x = [0.0, 0.2]
y = [0.0, 0.2]
[edge]
lease_s = {LEASE_S}
"""
SCENE = {"tags": [{"epc": "A1", "x": 0.1, "y": 0.1, "z": 0.5}]}
STILL_MM = 1.0  # the carriage "stands" when it moves less than this over the watch


def _port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _cli(*args):
    return [sys.executable, "-m", "rlsar.cli", *args]


class Emulated:
    """The emulator in this process, so its position can be read while the edge drives it."""

    def __init__(self):
        self.emu = GrblEmulator(time_scale=1.0, settings={"$110": "500.000", "$111": "500.000",
                                                          "$130": "300.000", "$131": "300.000"})
        self.emu.start()
        self.url = self.emu.port_url

    watch_s = 6.0  # its motion is exact: a carriage flying on at 8 mm/s shows within seconds

    def position_mm(self):
        return (float(self.emu.pos[0]), float(self.emu.pos[1]))

    def power_off(self):
        self.emu.stop()


@pytest.fixture(params=["firmware", "emulator"])
def board(request, tmp_path):
    b = (SteppedBoard(request.getfixturevalue("firmware_exe"), tmp_path / "grbl")
         if request.param == "firmware" else Emulated())
    yield b
    b.power_off()


@pytest.fixture
def files(tmp_path):
    (tmp_path / "small.toml").write_text(SMALL)
    (tmp_path / "scene.json").write_text(json.dumps(SCENE))
    return tmp_path


def _edge(files, board, port):
    proc = subprocess.Popen(
        _cli("edge", "--track", board.url, "--reader", "sim", "--scene", str(files / "scene.json"),
             "--config", str(files / "small.toml"), "--bind", f"tcp://127.0.0.1:{port}",
             "--record", str(files / "edge-rec")),
        stderr=subprocess.PIPE, text=True)
    line = proc.stderr.readline()
    assert "serving" in line, line
    return proc


def _run(files, port, *extra):
    return subprocess.Popen(
        _cli("run", "--edge", f"tcp://127.0.0.1:{port}", "--scene", str(files / "scene.json"),
             "--config", str(files / "small.toml"), "--planner", "spiral", "--max-steps", "1",
             "--json", str(files / "out.json"), "--no-db", *extra),
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)


def _wait_moving(board, timeout_s=60.0):
    start = board.position_mm()
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        now = board.position_mm()
        if abs(now[0] - start[0]) + abs(now[1] - start[1]) > 2.0:
            return
        time.sleep(0.1)
    pytest.fail("the carriage never started tau_init")


def _moved_mm(a, b):
    return max(abs(a[0] - b[0]), abs(a[1] - b[1]))


def _watch_s(board):
    """How long a stopped carriage is watched: 15 s on the firmware (the issue's bound)."""
    return getattr(board, "watch_s", 15.0)


def _stop(proc):
    if proc.poll() is None:
        proc.kill()
    proc.wait()
    proc.stderr.close()


@pytest.mark.slow  # about 25 s of watching the carriage, per board
def test_a_killed_server_stops_the_carriage_within_the_lease(files, board):
    port = _port()
    edge = _edge(files, board, port)
    run = _run(files, port)
    try:
        _wait_moving(board)
        time.sleep(1.0)  # mid-leg
        run.kill()  # kill -9: no goodbye, no more renewals
        killed = time.monotonic()
        time.sleep(LEASE_S + 2.0)
        stopped_at = board.position_mm()
        time.sleep(_watch_s(board))
        assert _moved_mm(board.position_mm(), stopped_at) < STILL_MM, \
            f"the carriage flew on from {stopped_at} to {board.position_mm()} mm"
        assert time.monotonic() - killed > LEASE_S + 2.0 + _watch_s(board)
        assert edge.poll() is None  # the edge serves on, for the next server
    finally:
        _stop(run)
        _stop(edge)
    kept = files / "edge-rec" / "feedback.csv"  # every row so far, on the edge's disk
    assert kept.exists() and len(kept.read_text().splitlines()) > 5


@pytest.mark.slow  # about 30 s, per board
def test_a_paused_edge_does_not_fly_on_when_it_wakes(files, board):
    port = _port()
    edge = _edge(files, board, port)
    run = _run(files, port, "--timeout", "2")
    try:
        _wait_moving(board)
        edge.send_signal(signal.SIGSTOP)  # a frozen Pi: grbl flies the move it holds meanwhile
        time.sleep(LEASE_S + 5.0)  # the server gives up after 2 s; the lease lapses after 3
        edge.send_signal(signal.SIGCONT)
        woke = board.position_mm()
        time.sleep(2.0)
        settled = board.position_mm()
        time.sleep(_watch_s(board))
        assert _moved_mm(board.position_mm(), settled) < STILL_MM, \
            f"after SIGCONT the carriage went from {settled} to {board.position_mm()} mm"
        assert _moved_mm(settled, woke) < 20.0  # at most the deceleration of a move under way
        assert run.wait(timeout=30) == 2
    finally:
        edge.send_signal(signal.SIGCONT)
        _stop(run)
        _stop(edge)


@pytest.mark.slow  # a scan stopped by its service manager
def test_a_stopped_edge_holds_the_track_before_it_exits(files):
    """On the emulator: the firmware's side of the hold is the lease tests' own."""
    board = Emulated()
    port = _port()
    edge = _edge(files, board, port)
    run = _run(files, port)
    try:
        _wait_moving(board)
        edge.send_signal(signal.SIGTERM)  # systemctl stop, a plain kill
        assert edge.wait(timeout=30) == 0
        exited_at = board.position_mm()
        time.sleep(2.0)  # grbl-sim's step log trails its reports on a busy machine
        stopped_at = board.position_mm()
        assert _moved_mm(stopped_at, exited_at) < 10.0  # at most the rest of a deceleration
        time.sleep(_watch_s(board))
        assert _moved_mm(board.position_mm(), stopped_at) < STILL_MM, \
            f"the carriage flew on from {stopped_at} to {board.position_mm()} mm"
    finally:
        _stop(run)
        _stop(edge)
        board.power_off()


def test_old_renewals_read_after_a_pause_do_not_renew_the_lease():
    now = [100.0]
    lease = Lease(3.0, clock=lambda: now[0])
    for k in range(3):  # renewals sent every second and read at once
        now[0] = 100.0 + k
        lease.renew(sent_s=5000.0 + k)
    assert lease.lapsed() is None
    now[0] = 130.0  # the edge wakes 28 s later and finds five renewals queued, sent long ago
    for k in range(3, 8):
        lease.renew(sent_s=5000.0 + k)
    reason = lease.lapsed()
    assert reason is not None and "edge.lease_s = 3" in reason and "new one" in reason
    lease.renew(sent_s=5030.0)  # a live server's renewal, sent now
    assert lease.lapsed() is None


def test_a_renewal_without_a_send_time_counts_from_when_it_is_read():
    now = [0.0]
    lease = Lease(2.0, clock=lambda: now[0])
    now[0] = 1.9
    lease.renew("not a time")
    now[0] = 3.8
    assert lease.lapsed() is None
    now[0] = 4.0
    assert lease.lapsed() is not None


def test_a_reader_url_that_cannot_work_is_refused_at_edge_start(tmp_path):
    for url, needle in (("llrp://", "not HOST[:PORT]"), ("llrp://reader:port", "not HOST[:PORT]"),
                        ("tmr://", "no port")):
        proc = subprocess.run(_cli("edge", "--track", "emulator", "--reader", url,
                                   "--bind", f"tcp://127.0.0.1:{_port()}"),
                              capture_output=True, text=True, timeout=60)
        assert proc.returncode == 2, proc.stderr
        lines = proc.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("rlsar: error:") and needle in lines[0], \
            proc.stderr


def test_a_thingmagic_url_without_its_library_is_refused_at_edge_start(tmp_path):
    pytest.importorskip("zmq")
    try:
        import mercury  # noqa: F401
    except ImportError:
        pass
    else:  # pragma: no cover - the vendor SDK is not installable here
        pytest.skip("python-mercuryapi is installed")
    proc = subprocess.run(_cli("edge", "--track", "emulator", "--reader", "tmr:///dev/ttyUSB9",
                               "--bind", f"tcp://127.0.0.1:{_port()}"),
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2, proc.stderr
    assert "pip install 'rlsar[thingmagic]'" in proc.stderr and "serving" not in proc.stderr


def test_a_secret_key_others_can_read_is_refused_with_the_fix(tmp_path):
    keys = tmp_path / "keys"
    assert subprocess.run(_cli("keys", str(keys)), capture_output=True).returncode == 0
    os.chmod(keys / "server.key_secret", 0o644)
    proc = subprocess.run(_cli("edge", "--track", "emulator", "--reader", "sim", "--scene", "store",
                               "--bind", f"tcp://127.0.0.1:{_port()}", "--keys", str(keys)),
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2, proc.stderr
    line = proc.stderr.strip().splitlines()[-1]
    assert "readable by others (mode 644)" in line and f"chmod 600 {keys / 'server.key_secret'}" in line


HOMED = """
[track]
x = [0.0, 0.045]
y = [0.0, 0.045]
machine_origin = [-0.045, -0.045]
speed_mm_min = 400.0
[region]
x = [0.0, 0.045]
y = [0.0, 0.045]
"""
HOMING = ("$130=50", "$131=50", "$25=3000", "$24=600", "$27=1", "$22=1", "$20=1")  # soft limits on


def _terminal(url, *lines, raw=b""):
    """What an integrator types at a terminal after a reset (the driver's checks bypassed)."""
    track = GrblTrack(url, TrackConfig(x=(0.0, 0.05), y=(0.0, 0.05), antenna_z=2.4,
                                       speed_mm_min=400.0))
    track.reset()
    for line in lines:
        track.command(line)
    if raw:
        track._write(raw)
        time.sleep(1.0)
    track.close()


def _hello(port):
    import zmq

    sock = zmq.Context.instance().socket(zmq.DEALER)
    sock.setsockopt(zmq.RCVTIMEO, 10000)
    sock.setsockopt(zmq.LINGER, 0)
    sock.connect(f"tcp://127.0.0.1:{port}")
    sock.send(json.dumps({"v": 2, "type": "hello"}).encode())
    try:
        return json.loads(sock.recv())
    finally:
        sock.close()


@pytest.mark.slow  # a board set up at its terminal, an edge and a server
@pytest.mark.parametrize("scenario", ["inches", "soft-limit alarm"])
def test_a_board_the_edge_cannot_use_is_named_on_the_server_in_one_line(firmware_exe, files,
                                                                        tmp_path, scenario):
    (tmp_path / "state").mkdir()
    board = Board(firmware_exe, tmp_path / "state")
    (files / "homed.toml").write_text(HOMED)
    scene = files / "scene.json"
    if scenario == "inches":
        _terminal(board.url, "$13=1")
        config, needle, fix = files / "small.toml", "send $13=0", ("$13=0",)
    else:  # soft limits on, unlocked by hand, then a jog past the travel: ALARM:2, locked
        _terminal(board.url, *HOMING)
        board.power_cycle()
        _terminal(board.url, "$X", raw=b"G53 G1 X-100 F400\n")
        config, needle, fix = files / "homed.toml", "track.home = true", ("$X",)
        scene = files / "homed-scene.json"
        scene.write_text(json.dumps({"tags": [{"epc": "A1", "x": 0.02, "y": 0.02, "z": 0.5}]}))
    port = _port()
    edge = subprocess.Popen(
        _cli("edge", "--track", board.url, "--reader", "sim", "--scene", str(scene),
             "--config", str(config), "--bind", f"tcp://127.0.0.1:{port}"),
        stderr=subprocess.PIPE, text=True)
    try:
        first = edge.stderr.readline()
        assert "cannot scan" in first and needle in first, first
        assert "serving" in edge.stderr.readline()
        run = subprocess.run(
            _cli("run", "--edge", f"tcp://127.0.0.1:{port}", "--scene", str(scene),
                 "--config", str(config), "--json", str(files / "never.json"), "--no-db"),
            capture_output=True, text=True, timeout=60)
        assert run.returncode == 2, run.stderr
        lines = run.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("rlsar: error: edge tcp://127.0.0.1:"), lines
        assert "cannot scan" in lines[0] and needle in lines[0], lines[0]
        assert edge.poll() is None  # still up, for the fix
        _terminal(board.url, *fix)  # fixed at the terminal: the next hello finds a usable board
        reply = _hello(port)
        assert "fault" not in reply and reply["position"] is not None, reply
    finally:
        _stop(edge)
        board.power_off()
