"""The grbl driver against the real grbl 1.1h firmware (grbl-sim) on a pseudo-terminal.

The firmware's simulator is a developer tool beside the project (``../shared/tools/grbl-sim``);
these tests build and run it when it is there and skip, saying so, when it is not.
"""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from rlsar.config import TrackConfig
from rlsar.devices.grbl import GarbledStatus, GrblError, GrblTrack, parse_status

# beside the project, or wherever RLSAR_GRBL_SIM says (a clone elsewhere, as CI makes)
GRBL_SIM = Path(os.environ.get("RLSAR_GRBL_SIM")
                or Path(__file__).resolve().parents[3] / "shared" / "tools" / "grbl-sim")
SMALL = TrackConfig(x=(0.0, 0.05), y=(0.0, 0.05), antenna_z=2.4, speed_mm_min=400.0)


@pytest.fixture(scope="module")
def firmware_exe(tmp_path_factory):
    if not (GRBL_SIM / "build.sh").exists():
        pytest.skip(f"the grbl firmware simulator is not on this machine ({GRBL_SIM})")
    out = tmp_path_factory.mktemp("grbl-build")
    subprocess.run(["bash", str(GRBL_SIM / "build.sh"), str(out)], check=True, capture_output=True,
                   timeout=120)
    return out / "grbl_sim.exe"


@pytest.fixture
def board(firmware_exe, tmp_path):
    """A fresh board (new EEPROM) on a pty; yields its serial URL."""
    port_file = tmp_path / "port"
    bridge = subprocess.Popen([sys.executable, str(GRBL_SIM / "grbl_pty.py"), str(firmware_exe),
                               "--dir", str(tmp_path / "state"), "--port-file", str(port_file)],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 10
    while not (port_file.exists() and port_file.read_text().strip()):
        assert time.monotonic() < deadline, "grbl-sim did not start"
        time.sleep(0.05)
    yield f"serial://{port_file.read_text().strip()}"
    bridge.send_signal(signal.SIGTERM)
    try:
        bridge.wait(timeout=5)
    except subprocess.TimeoutExpired:
        bridge.kill()
        bridge.wait()


def _configure(url, *settings):
    """Write settings the way an integrator does once, then let the caller reconnect."""
    track = GrblTrack(url, SMALL)
    track.connect()
    for line in settings:
        track.command(line)
    track.close()


def test_a_fresh_board_connects_and_moves_to_the_setpoint(board):
    track = GrblTrack(board, SMALL)
    track.connect()  # a fresh EEPROM: error:7 and the settings dump come before the greeting
    assert track.settings["$110"].startswith("500")
    rows = []
    track.move_to(0.02, 0.01, 400.0, lambda t, x, y: rows.append((t, x, y)))
    assert abs(rows[-1][1] - 0.02) < 1e-3 and abs(rows[-1][2] - 0.01) < 1e-3
    track.close()


def test_inches_are_refused_with_the_setting_named(board):
    _configure(board, "$13=1")
    track = GrblTrack(board, SMALL)
    with pytest.raises(GrblError, match=r"inches \(\$13=1\).*send \$13=0"):
        track.connect()
    track.close()


def test_a_max_rate_below_the_scan_speed_is_refused_with_the_numbers(board):
    fast = TrackConfig(x=SMALL.x, y=SMALL.y, antenna_z=2.4, speed_mm_min=1000.0)
    track = GrblTrack(board, fast)  # a fresh board's $110 = $111 = 500 mm/min
    with pytest.raises(GrblError, match=r"\$110=500.000 mm/min is below track.speed_mm_min = 1000"):
        track.connect()
    track.close()


def test_a_garbled_status_report_is_skipped_and_polled_again():
    """grbl-sim garbles a byte now and then (``<Run0MPos:…``); a real line can too."""
    with pytest.raises(GarbledStatus):
        parse_status("<Run0MPos:500.000,0.000,0.000|FS:0,0>", None)
    with pytest.raises(GarbledStatus):
        parse_status("<Idle|MPos:|FS:0,0>", None)

    class Port:  # the bytes a noisy line delivers: one garbled report, then a good one
        def __init__(self):
            self.replies = [b"<Idle|MPos:1.0x0,2.000,0.000|FS:0,0>\r\n",
                            b"<Idle|MPos:1.000,2.000,0.000|FS:0,0>\r\n"]
            self.asked = 0

        def write(self, data):
            self.asked += data.count(b"?")

        def flush(self):
            pass

        def read(self, n):
            return self.replies.pop(0) if self.replies and self.asked else b""

        def close(self):
            pass

    track = GrblTrack("loop://", SMALL)
    track.port = Port()
    assert track.poll() == (0.001, 0.002)
    assert track.garbled_reports == 1 and track.port.asked == 2




@pytest.mark.slow  # over 5 s: four moves on the real firmware
@pytest.mark.parametrize("report", ["$10=1", "$10=0"])  # machine or work positions reported
@pytest.mark.parametrize("offset", ["G10 L2 P1 X7 Y3", "G92 X5 Y5"])  # a G54 or a G92 work offset
def test_a_work_offset_changes_nothing_setpoints_are_track_coordinates(board, report, offset):
    _configure(board, report)
    track = GrblTrack(board, SMALL)
    track.connect()
    track.command(offset)  # an everyday state of a real gantry, set after the driver connected
    track.close()
    track = GrblTrack(board, SMALL)
    track.connect()  # a reset: the driver reads the offsets in force ($#)
    rows = []
    track.move_to(0.03, 0.02, 400.0, lambda t, x, y: rows.append((t, x, y)))  # arrives, no hang
    assert abs(rows[-1][1] - 0.03) < 1e-3 and abs(rows[-1][2] - 0.02) < 1e-3
    assert abs(track.poll()[0] - 0.03) < 1e-3
    track.close()
