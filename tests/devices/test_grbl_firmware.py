"""The grbl driver against the real grbl 1.1h firmware (grbl-sim) on a pseudo-terminal.

The firmware's simulator is a developer tool beside the project (``../shared/tools/grbl-sim``);
these tests build and run it when it is there and skip, saying so, when it is not.
"""

import dataclasses
import os
import signal
import threading
import time

import pytest

from rlsar.config import TrackConfig
from rlsar.devices.grbl import GarbledStatus, GrblError, GrblTrack, parse_status
from rlsar.errors import TrackError
from tests.devices.firmware import Board

# grbl-sim runs grbl's stepper interrupt and its main loop on two threads that share state without
# locks (its README); under load the stepper was seen to sit still for 10 s in Run while reports
# still came. A real board's interrupt cannot starve, so the driver's default track.stall_s stays
# 10 s; on the simulator a move is given 30 s without a step before it is a fault.
SIMULATOR_STALL_S = 30.0
SMALL = TrackConfig(x=(0.0, 0.05), y=(0.0, 0.05), antenna_z=2.4, speed_mm_min=400.0,
                    stall_s=SIMULATOR_STALL_S)


# grbl-sim steps the AVR's 16 MHz clock in software (about 1.3 cores here) and falls behind real
# time when the machine is busy (a CI run measured 0.45x real time). The driver gives a move up on
# lost progress, not on lost time, so the tests need no allowance for it.


@pytest.fixture
def rig(firmware_exe, tmp_path):
    """A fresh board (new EEPROM) on a pty."""
    (tmp_path / "state").mkdir()
    b = Board(firmware_exe, tmp_path / "state")
    yield b
    b.power_off()


@pytest.fixture
def board(rig):
    """A fresh board's serial URL."""
    return rig.url


def _configure(url, *lines):
    """Lines an integrator types once at a terminal after a reset (the driver's checks bypassed)."""
    track = GrblTrack(url, SMALL)
    track.reset()
    for line in lines:
        track.command(line)
    track.close()


HOMING = ("$130=50", "$131=50", "$25=3000", "$24=600", "$27=1", "$22=1", "$20=1")  # soft limits on
HOMED = TrackConfig(x=(0.0, 0.045), y=(0.0, 0.045), antenna_z=2.4, speed_mm_min=400.0,
                    machine_origin=(-0.045, -0.045), stall_s=SIMULATOR_STALL_S)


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


def test_homing_on_starts_locked_and_is_refused_naming_h_and_x(rig):
    _configure(rig.url, *HOMING)
    url = rig.power_cycle()  # grbl locks itself in Alarm at power-up when $22=1
    track = GrblTrack(url, HOMED)
    with pytest.raises(GrblError, match=r"locked in Alarm until homed.*track.home = true.*\$H.*\$X"):
        track.connect()
    track.close()


@pytest.mark.slow  # a homing cycle
def test_homing_that_fails_is_one_line_not_a_hang(rig):
    """grbl-sim simulates no limit switches (its pins read as closed): ``$H`` fails, as a board
    with a stuck switch would, and the driver says so in one line within the cycle's bound."""

    _configure(rig.url, *HOMING)
    url = rig.power_cycle()
    track = GrblTrack(url, dataclasses.replace(HOMED, home=True))
    started = time.monotonic()
    with pytest.raises(GrblError, match=r"homing") as failed:
        track.connect()
    assert "\n" not in str(failed.value)
    assert time.monotonic() - started < track.homing_timeout_s() + 1
    track.close()


@pytest.mark.slow  # a move on the real firmware
def test_after_unlocking_machine_space_is_negative_and_the_origin_maps_the_track(rig):
    _configure(rig.url, *HOMING)
    url = rig.power_cycle()
    track = GrblTrack(url, HOMED)
    with pytest.raises(GrblError, match="locked in Alarm"):
        track.connect()
    assert "Caution: Unlocked" in track.command("$X")[0]  # by hand, after checking the track
    track.close()
    positive = TrackConfig(x=(0.0, 0.04), y=(0.0, 0.04), antenna_z=2.4, speed_mm_min=400.0)
    track = GrblTrack(url, positive)
    with pytest.raises(GrblError, match=r"outside grbl's travel \[-0.05, 0\] m.*negative after "
                                        r"homing.*set track.machine_origin x to -0.05"):
        track.connect()
    track.close()
    track = GrblTrack(url, HOMED)
    track.connect()
    rows = []
    track.move_to(0.03, 0.02, 400.0, lambda t, x, y: rows.append((x, y)))  # soft limits allow it
    assert rows[-1] == pytest.approx((0.03, 0.02), abs=1e-3)
    mpos = track._status().mpos_mm
    assert mpos[:2] == pytest.approx((-15.0, -25.0), abs=1.0)  # machine = track + origin
    track.close()


def test_check_mode_ends_the_move_at_once_naming_c(board):
    track = GrblTrack(board, SMALL)
    track.connect()
    track.command("$C")
    with pytest.raises(GrblError, match=r"state Check.*check mode \(\$C\).*send \$C"):
        track.move_to(0.01, 0.01, 400.0, lambda *a: None)
    track.close()


def test_a_board_woken_from_sleep_is_refused_until_unlocked(board):
    track = GrblTrack(board, SMALL)
    track.connect()
    track.command("$SLP")
    track.close()
    track = GrblTrack(board, SMALL)
    with pytest.raises(GrblError, match=r"state Alarm: unlock with \$X"):
        track.connect()  # the reset wakes grbl in Alarm
    track.close()


FEED_DOWN_10 = b"\x92"  # grbl 1.1's realtime byte: feed override -10 %


@pytest.mark.slow  # a 20 mm move at half its feed on a simulator slower than real time
def test_a_feed_override_turned_to_half_mid_move_completes_and_is_reported(board):
    """20 mm, so that the five override steps land well before the deceleration to the target.

    (On a 10 mm move, one full-suite run on two busy cores saw grbl-sim report Run 1.8 mm
    short of the target for 30 s after the steps; alone it passed every time.)
    """
    notices = []
    track = GrblTrack(board, SMALL, on_notice=notices.append)
    track.connect()
    rows = []

    def operator_turns_the_feed_down(t, x, y):  # a pendant's feed knob, a step per 0.1 s
        rows.append((t, x, y))  # (grbl takes one override step per pass of its main loop)
        if 2 <= len(rows) <= 6:
            track.port.write(FEED_DOWN_10)

    track.move_to(0.02, 0.0, 400.0, operator_turns_the_feed_down)
    assert abs(rows[-1][1] - 0.02) < 1e-3
    assert track.feed_override_pct == 50
    assert any("feed override is now 50 %" in n for n in notices), notices
    track.close()


@pytest.mark.slow  # a 20 s feed hold, as someone walks under the track, then the rest of the move
def test_a_20_s_feed_hold_then_resume_completes_the_scan_telling_the_server_once(board):
    notices = []
    track = GrblTrack(board, SMALL, on_notice=notices.append)
    track.connect()
    rows = []
    resume = threading.Timer(20.0, lambda: track.port.write(b"~"))

    def operator_holds(t, x, y):
        rows.append((x, y))
        if len(rows) == 2:
            track.hold()
            resume.start()

    started = time.monotonic()
    try:
        track.move_to(0.01, 0.0, 400.0, operator_holds)
    finally:
        resume.cancel()
    assert time.monotonic() - started > 20.0  # longer than track.stall_s = 10 s: a hold is no stall
    assert abs(rows[-1][0] - 0.01) < 1e-3
    held = [n for n in notices if "held" in n]
    assert len(held) == 1 and "Hold" in held[0] and "hold_max_s" in held[0], notices
    assert notices[-1] == "the track is moving again"
    track.close()


@pytest.mark.slow  # waits out a hold_max_s of 2 s
def test_a_hold_longer_than_hold_max_s_ends_the_move_naming_the_key(board):
    track = GrblTrack(board, dataclasses.replace(SMALL, hold_max_s=2.0))
    track.connect()
    rows = []

    def operator_holds(t, x, y):
        rows.append((x, y))
        if len(rows) == 2:
            track.hold()

    started = time.monotonic()
    with pytest.raises(GrblError, match=r"held \(Hold\) for more than 2 s \(track.hold_max_s\)"):
        track.move_to(0.01, 0.0, 400.0, operator_holds)
    assert time.monotonic() - started < 2.0 + 3.0 and rows[-1][0] < 0.01
    track.close()


def test_a_carriage_outside_the_bounds_is_refused_before_it_moves(board):
    inner = dataclasses.replace(SMALL, x=(0.02, 0.05), y=(0.02, 0.05))  # a scene's tighter bounds
    track = GrblTrack(board, inner)
    track.connect()  # a fresh board stands at machine (0, 0): outside
    with pytest.raises(TrackError, match=r"carriage is at \(0.0000, 0.0000\) m, outside the track "
                                         r"bounds x \[0.02, 0.05\].*nothing was moved"):
        track.move_to(0.03, 0.03, 400.0, lambda *a: None)
    time.sleep(0.5)
    assert track.poll() == (0.0, 0.0)
    track.close()


def test_a_speed_below_the_minimum_is_refused_before_anything_is_sent(board):
    track = GrblTrack(board, SMALL)
    track.connect()
    with pytest.raises(TrackError, match=r"speed 0.04 mm/min is below .*track.min_speed_mm_min = 10"):
        track.move_to(0.01, 0.0, 0.04, lambda *a: None)
    assert track.poll() == (0.0, 0.0)
    track.close()


@pytest.mark.slow  # the 5 s status deadline
def test_a_board_that_stops_answering_mid_move_is_a_clear_error(rig):
    track = GrblTrack(rig.url, SMALL)
    track.connect()
    rows = []
    pid = rig.firmware_pid()

    def freeze(t, x, y):
        rows.append((x, y))
        if len(rows) == 3:
            os.kill(pid, signal.SIGSTOP)  # the board hangs: the port stays open and silent

    try:
        with pytest.raises(GrblError, match=r"no status report within 5 s"):
            track.move_to(0.03, 0.0, 400.0, freeze)
    finally:
        os.kill(pid, signal.SIGCONT)
    assert len(rows) == 3
    track.close()


class EmulatedBoard:
    """The emulator behind the same three verbs as :class:`Board`; its settings are its EEPROM."""

    def __init__(self):
        from rlsar.devices.grbl_emulator import GrblEmulator

        self._cls = GrblEmulator
        self.emu = GrblEmulator(time_scale=1.0, settings={"$110": "500.000", "$111": "500.000",
                                                          "$130": "200.000", "$131": "200.000"}).start()
        self.url = self.emu.port_url

    def power_cycle(self):
        settings, g54 = dict(self.emu.settings), tuple(self.emu.g54)
        self.emu.stop()
        self.emu = self._cls(time_scale=1.0, settings=settings, wco_mm=g54).start()
        self.url = self.emu.port_url
        return self.url

    def power_off(self):
        self.emu.stop()


@pytest.fixture(params=["firmware", "emulator"])
def either(request, firmware_exe, tmp_path):
    """The real firmware and the emulator, for the tests that they must agree on."""
    if request.param == "firmware":
        (tmp_path / "state").mkdir()
        b = Board(firmware_exe, tmp_path / "state")
    else:
        b = EmulatedBoard()
    yield b
    b.power_off()


def _outcome(url, config=SMALL, then=None):
    """What the driver makes of the board: 'arrived at (x, y)' or the error's text."""
    track = GrblTrack(url, config)
    try:
        track.connect()
        if then is not None:
            then(track)
        rows = []
        track.move_to(0.01, 0.005, 400.0, lambda t, x, y: rows.append((x, y)))
        return f"arrived at ({rows[-1][0]:.3f}, {rows[-1][1]:.3f})"
    except GrblError as exc:
        return str(exc)
    finally:
        track.close()


@pytest.mark.slow  # five short scenarios on each board
def test_the_emulator_agrees_with_the_firmware(either):
    def asleep_then_reconnect(track):
        track.command("$SLP")
        track.connect()

    seen = {}
    _configure(either.url, "$10=0", "G10 L2 P1 X7 Y3")  # work positions, a G54 offset
    seen["offset"] = _outcome(either.power_cycle())
    _configure(either.url, "$10=1", "$13=1")
    seen["inches"] = _outcome(either.url)
    _configure(either.url, "$13=0")
    seen["check"] = _outcome(either.url, then=lambda t: t.command("$C"))
    seen["sleep"] = _outcome(either.url, then=asleep_then_reconnect)
    _configure(either.url, "$X", "$22=1")
    seen["homing"] = _outcome(either.power_cycle(),
                              TrackConfig(SMALL.x, SMALL.y, 2.4, 400.0, machine_origin=(-0.1, -0.1)))
    assert seen == {
        "offset": "arrived at (0.010, 0.005)",
        "inches": "grbl reports positions in inches ($13=1); rlsar works in mm: send $13=0",
        "check": "grbl: the move to (0.010, 0.005) m stopped in state Check: grbl is in check mode "
                 "($C): it parses G-code but does not move; send $C to leave it",
        "sleep": "grbl: cannot scan from state Alarm: unlock with $X after checking the track "
                 "(or home with $H)",
        "homing": "grbl is locked in Alarm until homed (homing is on, $22=1): set track.home = true "
                  "to run $H at connect, or home ($H) or unlock ($X) the board yourself after "
                  "checking the track",
    }


def test_doctor_on_the_firmware_passes_a_good_board_and_names_inches(board, tmp_path, capsys):
    from rlsar.cli import main

    (tmp_path / "small.toml").write_text(
        "[track]\nx = [0.0, 0.05]\ny = [0.0, 0.05]\nspeed_mm_min = 400.0\n"
        "[region]\nx = [0.0, 0.05]\ny = [0.0, 0.05]\n")
    args = ["doctor", "--track", board, "--reader", "sim", "--config", str(tmp_path / "small.toml")]
    assert main(args) == 0
    out = capsys.readouterr().out
    assert "grbl 1.1h" in out and "state Idle" in out and "rig ready" in out
    _configure(board, "$13=1")
    assert main(args) == 2
    captured = capsys.readouterr()
    assert "PROBLEM  grbl reports positions in inches ($13=1)" in captured.out
    assert captured.err.strip() == "rlsar: error: rig not ready: 1 problem(s)"
