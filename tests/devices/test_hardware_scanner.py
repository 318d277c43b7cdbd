import numpy as np
import pytest

from rlsar.config import Settings
from rlsar.devices.grbl import GrblTrack
from rlsar.devices.grbl_emulator import GrblEmulator
from rlsar.devices.readers import SimReader
from rlsar.devices.scanner import HardwareScanner, ScanAborted
from rlsar.errors import TrackError
from rlsar.records import Move, Scene, SceneTag, read_feedback, read_reads
from rlsar.sar.localizer import Localizer

SCENE = Scene((SceneTag("A1", 0.3, 0.3, 0.6),))


def _settings():
    return Settings().replace("sim", read_rate_hz=200.0)


@pytest.mark.slow  # over 5 s
def test_hardware_in_the_loop_scan_records_and_localizes(tmp_path):
    emu = GrblEmulator(time_scale=30.0).start()
    try:
        track = GrblTrack(emu.port_url, _settings().track)
        track.connect()
        reader = SimReader(SCENE, _settings(), rng=np.random.default_rng(0))
        scanner = HardwareScanner(track, reader, record=tmp_path)
        moves = [Move(0.0, 0.6, 1000), Move(0.6, 0.6, 1000), Move(0.6, 0.0, 1000),
                 Move(0.0, 0.0, 1000, read=False)]
        log = scanner.scan(moves)
        assert len(log.feedback) > 50 and len(log.reads) > 500
        on_disk = read_reads(tmp_path / "measurements.csv")
        assert len(on_disk) == len(log.reads)
        assert len(read_feedback(tmp_path / "feedback.csv")) == len(log.feedback)
        (est,) = Localizer(_settings(), ["A1"]).update(log)
        assert np.linalg.norm(np.subtract(est.position[:2], (0.3, 0.3))) < 0.15
    finally:
        emu.stop()


def test_alarm_mid_scan_stops_and_keeps_what_was_read(tmp_path):
    emu = GrblEmulator(time_scale=30.0, alarm_after_s=0.6).start()
    try:
        track = GrblTrack(emu.port_url, _settings().track)
        track.connect()
        reader = SimReader(SCENE, _settings(), rng=np.random.default_rng(1))
        scanner = HardwareScanner(track, reader, record=tmp_path)
        with pytest.raises(ScanAborted, match="ALARM:1") as info:
            scanner.scan([Move(2.0, 0.0, 1000), Move(2.0, 1.0, 1000)])
        assert len(info.value.log.reads) > 0
        assert len(read_reads(tmp_path / "measurements.csv")) == len(info.value.log.reads)
        assert emu.lines[-1].startswith("G53 G1")  # nothing more was sent after the alarm
    finally:
        emu.stop()


def test_an_out_of_bounds_trajectory_is_refused_before_moving(tmp_path):
    emu = GrblEmulator(time_scale=30.0).start()
    try:
        track = GrblTrack(emu.port_url, _settings().track)
        track.connect()
        scanner = HardwareScanner(track, SimReader(SCENE, _settings(), rng=np.random.default_rng(0)))
        with pytest.raises(TrackError, match="move 2"):
            scanner.scan([Move(0.5, 0.5), Move(5.0, 0.5)])
        assert emu.moves == []
    finally:
        emu.stop()


def test_a_carriage_outside_a_scenes_tighter_bounds_is_refused_before_it_moves(tmp_path):
    """Seen before: the first leg was flown from outside the bounds and the edge answered done."""
    emu = GrblEmulator(time_scale=30.0).start()
    try:
        tight = _settings().replace("track", x=(0.5, 2.5), y=(0.5, 1.5))
        track = GrblTrack(emu.port_url, tight.track)
        track.connect()  # the carriage stands at (0, 0)
        scanner = HardwareScanner(track, SimReader(SCENE, tight, rng=np.random.default_rng(0)),
                                  record=tmp_path)
        with pytest.raises(ScanAborted, match=r"carriage is at \(0.0000, 0.0000\) m, outside the "
                                              r"track bounds x \[0.5, 2.5\], y \[0.5, 1.5\] m"):
            scanner.scan([Move(1.0, 1.0), Move(2.0, 1.0)])
        assert emu.moves == []
    finally:
        emu.stop()


def test_a_move_too_slow_for_the_track_is_refused_before_moving():
    emu = GrblEmulator(time_scale=30.0).start()
    try:
        track = GrblTrack(emu.port_url, _settings().track)
        track.connect()
        scanner = HardwareScanner(track, SimReader(SCENE, _settings(), rng=np.random.default_rng(0)))
        with pytest.raises(TrackError, match=r"move 2: speed 0.04 mm/min is below the slowest the "
                                             r"track flies, track.min_speed_mm_min = 10 mm/min"):
            scanner.scan([Move(0.5, 0.5), Move(1.0, 0.5, 0.04)])
        assert emu.moves == []
    finally:
        emu.stop()
