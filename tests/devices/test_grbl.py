import threading
import time

import pytest

from rlsar.config import TrackConfig
from rlsar.devices.grbl import GrblError, GrblTrack, parse_status
from rlsar.devices.grbl_emulator import GrblEmulator
from rlsar.errors import TrackError


@pytest.fixture
def emulator():
    emu = GrblEmulator(time_scale=20.0).start()
    yield emu
    emu.stop()


def test_status_reports_parse_in_any_order_with_wco():
    s, wco = parse_status("<Run|FS:1000,0|WCO:10.000,5.000,0.000|WPos:1.000,2.000,0.000>", None)
    assert s.state == "Run" and s.mpos_mm == (11.0, 7.0, 0.0) and wco == (10.0, 5.0, 0.0)
    s, _ = parse_status("<Idle|WPos:0.000,0.000,0.000|FS:0,0>", wco)
    assert s.mpos_mm == (10.0, 5.0, 0.0)
    s, _ = parse_status("<Hold:0|MPos:3.5,4.25,0|Ov:100,100,100>", None)
    assert s.state == "Hold" and s.mpos_mm[:2] == (3.5, 4.25)


def test_moves_arrive_in_mm_at_the_feed_and_feedback_is_parsed(emulator):
    track = GrblTrack(emulator.port_url, TrackConfig())
    track.connect()
    assert track.settings["$130"] == "3000.000"
    assert "G21 G90" in emulator.lines
    rows = []
    track.move_to(0.5, 0.25, 1000.0, lambda t, x, y: rows.append((t, x, y)))
    assert emulator.moves == [(500.0, 250.0, 1000.0)]
    assert rows[-1][1:] == pytest.approx((0.5, 0.25), abs=1e-6)
    assert len(rows) >= 5 and all(b[0] > a[0] for a, b in zip(rows, rows[1:], strict=False))
    xs = [r[1] for r in rows]
    assert xs == sorted(xs)  # the carriage advances along the line
    track.close()


def test_work_positions_become_machine_positions():
    emu = GrblEmulator(time_scale=20.0, wco_mm=(100.0, 50.0, 0.0), settings={"$10": "0"}).start()
    try:
        track = GrblTrack(emu.port_url, TrackConfig())
        track.connect()
        rows = []
        track.move_to(0.2, 0.1, 2000.0, lambda t, x, y: rows.append((x, y)))
        assert rows[-1] == pytest.approx((0.2, 0.1), abs=1e-6)
    finally:
        emu.stop()


def test_out_of_bounds_setpoints_never_reach_the_port(emulator):
    track = GrblTrack(emulator.port_url, TrackConfig())
    track.connect()
    sent = len(emulator.lines)
    with pytest.raises(TrackError, match="outside the track bounds"):
        track.move_to(3.2, 1.0, 1000.0, lambda *a: None)
    assert len(emulator.lines) == sent and emulator.moves == []


def test_alarm_mid_move_stops_with_a_feed_hold_and_keeps_the_feedback():
    emu = GrblEmulator(time_scale=1.0, alarm_after_s=0.5).start()
    try:
        track = GrblTrack(emu.port_url, TrackConfig())
        track.connect()
        rows = []
        with pytest.raises(GrblError, match="ALARM:1: hard limit"):
            track.move_to(2.0, 0.0, 6000.0, lambda t, x, y: rows.append((t, x, y)))
        assert len(rows) >= 3 and 0 < rows[-1][1] < 2.0
    finally:
        emu.stop()


@pytest.mark.slow  # over 5 s
def test_a_silent_port_is_a_clear_error():
    import os
    import tty

    master, slave = os.openpty()
    tty.setraw(slave)
    try:
        track = GrblTrack(f"serial://{os.ttyname(slave)}", TrackConfig())
        with pytest.raises(GrblError, match="no 'Grbl 1.1' greeting"):
            track.connect()
    finally:
        os.close(master)
        os.close(slave)


def test_track_bounds_beyond_grbls_travel_are_refused(emulator):
    track = GrblTrack(emulator.port_url, TrackConfig(x=(0.0, 3.5)))
    with pytest.raises(GrblError, match=r"track.x \[0, 3.5\] m .* outside grbl's travel \[0, 3\] m \(\$130="):
        track.connect()
    assert emulator.moves == []


HOMING = {"$22": "1", "$20": "1", "$130": "3000.000", "$131": "2000.000", "$25": "6000.000",
          "$24": "6000.000", "$27": "0.500"}
HOMED = TrackConfig(machine_origin=(-3.0, -2.0), home=True)  # the track is the negative travel


def test_homing_opt_in_homes_at_connect_and_maps_the_track_onto_negative_machine_space():
    emu = GrblEmulator(time_scale=50.0, settings=HOMING).start()
    try:
        track = GrblTrack(emu.port_url, HOMED)
        track.connect()  # locked in Alarm at power-up; $H homes to machine 0
        assert "$H" in emu.lines and track.position_m == pytest.approx((3.0, 2.0))
        rows = []
        track.move_to(0.5, 0.25, 6000.0, lambda t, x, y: rows.append((x, y)))
        assert emu.moves[-1][:2] == pytest.approx((-2500.0, -1750.0))  # machine = track + origin
        assert rows[-1] == pytest.approx((0.5, 0.25), abs=1e-6)  # feedback in track coordinates
    finally:
        emu.stop()


def test_homing_off_at_the_board_or_not_asked_for_is_one_line():
    emu = GrblEmulator(settings=HOMING).start()
    try:
        with pytest.raises(GrblError, match=r"locked in Alarm until homed.*\$H.*\$X"):
            GrblTrack(emu.port_url, TrackConfig(machine_origin=(-3.0, -2.0))).connect()
    finally:
        emu.stop()
    emu = GrblEmulator().start()
    try:
        with pytest.raises(GrblError, match=r"track.home = true but homing is disabled.*\$22=0"):
            GrblTrack(emu.port_url, TrackConfig(home=True)).connect()
    finally:
        emu.stop()


def test_a_track_outside_the_negative_travel_is_refused_with_the_origin_to_use():
    emu = GrblEmulator(time_scale=50.0, settings=HOMING).start()
    try:
        with pytest.raises(GrblError, match=r"outside grbl's travel \[-3, 0\] m .*set "
                                            r"track.machine_origin x to -3"):
            GrblTrack(emu.port_url, TrackConfig(home=True)).connect()
        assert emu.moves == []
    finally:
        emu.stop()


@pytest.mark.slow  # waits out the homing bound: about 5 s
def test_a_homing_cycle_that_never_finds_its_switch_is_reset_within_its_bound():
    emu = GrblEmulator(settings={**HOMING, "$130": "50", "$131": "50"}, limit_switches=False).start()
    try:
        track = GrblTrack(emu.port_url, TrackConfig(x=(0.0, 0.05), y=(0.0, 0.05),
                                                    machine_origin=(-0.05, -0.05), home=True))
        with pytest.raises(GrblError, match=r"homing \(\$H\) did not finish within \d+ s"):
            track.connect()
        assert emu.lines.count("$H") == 1
    finally:
        emu.stop()


def test_an_open_safety_door_is_waited_out_and_the_move_completes_once_closed():
    emu = GrblEmulator(time_scale=1.0).start()
    try:
        notices = []
        track = GrblTrack(emu.port_url, TrackConfig(), on_notice=notices.append)
        track.connect()
        rows = []

        def door_opens_then_closes(t, x, y):
            rows.append((x, y))
            if len(rows) == 2:
                emu.open_door()
                threading.Timer(1.5, lambda: (emu.open_door(False), track.port.write(b"~"))).start()

        track.move_to(0.1, 0.0, 6000.0, door_opens_then_closes)
        assert abs(rows[-1][0] - 0.1) < 1e-3
        assert [n.split(" at ")[0] for n in notices] == ["the track is held (Door)",
                                                          "the track is moving again"]
        assert "the safety door is open: close it, then resume with ~" in notices[0]
    finally:
        emu.stop()


def test_a_door_open_longer_than_hold_max_s_ends_the_move_with_a_feed_hold():
    emu = GrblEmulator(time_scale=1.0).start()
    try:
        track = GrblTrack(emu.port_url, TrackConfig(hold_max_s=1.0))
        track.connect()
        rows = []

        def door_opens(t, x, y):
            rows.append((x, y))
            if len(rows) == 2:
                emu.open_door()

        started = time.monotonic()
        with pytest.raises(GrblError, match=r"held \(Door\) for more than 1 s \(track.hold_max_s\).*"
                                            r"safety door"):
            track.move_to(0.1, 0.0, 6000.0, door_opens)
        assert time.monotonic() - started < 3.0 and 0 < rows[-1][0] < 0.1
    finally:
        emu.stop()


def test_a_move_that_stops_progressing_is_given_up_after_stall_s_naming_the_key():
    emu = GrblEmulator(time_scale=1.0).start()
    try:
        track = GrblTrack(emu.port_url, TrackConfig(stall_s=1.0))
        track.connect()
        rows = []

        def jams(t, x, y):
            rows.append((x, y))
            if len(rows) == 2:
                emu.jammed = True  # grbl says Run, the position stops changing

        started = time.monotonic()
        with pytest.raises(GrblError, match=r"made no progress for 1 s \(track.stall_s; state Run"):
            track.move_to(0.1, 0.0, 6000.0, jams)
        assert time.monotonic() - started < 3.0 and 0 < rows[-1][0] < 0.1
        deadline = time.monotonic() + 1.0
        while not emu._hold and time.monotonic() < deadline:
            time.sleep(0.01)
        assert emu._hold  # the driver sent a feed hold
    finally:
        emu.stop()


def test_a_slow_move_is_never_given_up_while_it_progresses():
    emu = GrblEmulator(time_scale=1.0).start()
    try:
        notices = []
        track = GrblTrack(emu.port_url, TrackConfig(stall_s=1.0), on_notice=notices.append)
        track.connect()
        emu._override(0x92)  # the feed turned down to 10 % before the move: 0.6 mm/s
        for _ in range(8):
            emu._override(0x92)
        rows = []
        track.move_to(0.002, 0.0, 360.0, lambda t, x, y: rows.append((t, x)))
        assert rows[-1][0] - rows[0][0] > 3.0 and abs(rows[-1][1] - 0.002) < 1e-4
        assert notices == ["grbl's feed override is now 10 %: the track moves at 10 % of the "
                           "scan speed"]
    finally:
        emu.stop()


def test_a_read_only_query_whose_ok_was_garbled_is_asked_again_a_move_is_not():
    """A garbled byte can eat an ``ok`` (grbl-sim under load, a noisy cable): ``$$`` is asked
    once more; a motion line is never repeated."""
    class Port:  # answers each line it is sent; the first ``$$`` loses its ``ok``
        def __init__(self):
            self.sent, self.pending = [], b""

        def write(self, data):
            line = data.decode().strip()
            self.sent.append(line)
            if line == "$$":
                first = self.sent.count("$$") == 1
                self.pending += b"$110=500.000\r\n" + (b"oj\r\n" if first else b"ok\r\n")

        def flush(self):
            pass

        def read(self, n):
            out, self.pending = self.pending, b""
            return out

        def close(self):
            pass

    track = GrblTrack("loop://", TrackConfig())
    track.port = Port()
    assert track.query("$$", timeout_s=0.2) == ["$110=500.000"] and track.port.sent == ["$$", "$$"]
    with pytest.raises(GrblError, match=r"no answer to 'G1 X1'"):
        track.command("G1 X1", timeout_s=0.2)
    assert track.port.sent[-1] == "G1 X1" and track.port.sent.count("G1 X1") == 1
