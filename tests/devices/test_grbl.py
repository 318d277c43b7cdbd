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
    emu = GrblEmulator(time_scale=20.0, wco_mm=(100.0, 50.0, 0.0)).start()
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
    with pytest.raises(GrblError, match=r"track.x \[0.0, 3.5\] m exceeds grbl's travel \$130"):
        track.connect()
    assert emulator.moves == []
