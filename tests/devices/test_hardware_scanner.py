import math
import types

import numpy as np
import pytest

from rlsar.config import Settings
from rlsar.devices.grbl import GrblTrack
from rlsar.devices.grbl_emulator import GrblEmulator
from rlsar.devices.readers import LlrpReader, SimReader, ThingMagicReader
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


def test_thingmagic_reads_convert_to_spec_units():
    tag = types.SimpleNamespace(epc=b"E2000017221101441890A001", rssi=-61, phase=90,
                                frequency=915250, timestamp=1700000000.25, antenna=1)
    reads = ThingMagicReader("tmr:///dev/null").convert(tag)
    assert reads.epc[0] == "E2000017221101441890A001" and reads.frequency_hz[0] == 915.25e6
    assert reads.phase_rad[0] == pytest.approx(math.pi / 2) and reads.rssi_dbm[0] == -61


def test_thingmagic_driver_against_a_stand_in_mercury_module(monkeypatch):
    calls = {}

    class FakeReader:
        def __init__(self, uri):
            calls["uri"] = uri

        def set_region(self, r):
            calls["region"] = r

        def set_hop_table(self, t):
            calls["hop"] = t

        def set_read_plan(self, ants, proto, read_power):
            calls["plan"] = (ants, proto, read_power)

        def start_reading(self, cb):
            cb(types.SimpleNamespace(epc=b"ABCD", rssi=-50, phase=45, frequency=915250,
                                     timestamp=5.0, antenna=1))

        def stop_reading(self):
            calls["stopped"] = True

    monkeypatch.setitem(__import__("sys").modules, "mercury", types.SimpleNamespace(Reader=FakeReader))
    got = []
    reader = ThingMagicReader("tmr:///dev/ttyACM0")
    reader.start(got.append)
    reader.stop()
    assert calls["hop"] == [915250] and calls["plan"] == ([1], "GEN2", 3000) and calls["stopped"]
    assert got[0].epc[0] == "ABCD" and got[0].phase_rad[0] == pytest.approx(math.pi / 4)


def test_llrp_tag_reports_convert_to_spec_units():
    reports = [{"EPC": b"e2801160600002", "ChannelIndex": 3, "ImpinjRFPhaseAngle": 1024,
                "ImpinjPeakRSSI": -5525, "FirstSeenTimestampUTC": 1700000000500000, "AntennaID": 2},
               {"EPC": b"e2801160600002", "ChannelIndex": 1, "PeakRSSI": -60}]  # no phase: skipped
    reads = LlrpReader("reader.local").convert(reports)
    assert len(reads) == 1 and reads.epc[0] == "E2801160600002"
    assert reads.frequency_hz[0] == pytest.approx(903.75e6)
    assert reads.phase_rad[0] == pytest.approx(math.pi / 2) and reads.rssi_dbm[0] == -55.25
    assert reads.t[0] == pytest.approx(1700000000.5) and reads.antenna[0] == 2


def test_llrp_driver_against_a_stand_in_sllurp(monkeypatch):
    import sys

    seen = {}

    class Config:
        def __init__(self, d):
            seen["config"] = d

    class Client:
        def __init__(self, host, port, config):
            seen["addr"] = (host, port)

        def add_tag_report_callback(self, cb):
            seen["cb"] = cb

        def connect(self):
            seen["cb"](self, [{"EPC": b"abcd", "ChannelIndex": 1, "ImpinjRFPhaseAngle": 2048,
                               "ImpinjPeakRSSI": -6000, "FirstSeenTimestampUTC": 2_000_000}])

        def disconnect(self):
            seen["closed"] = True

    llrp = types.SimpleNamespace(LLRPReaderConfig=Config, LLRPReaderClient=Client)
    monkeypatch.setitem(sys.modules, "sllurp", types.SimpleNamespace(llrp=llrp))
    monkeypatch.setitem(sys.modules, "sllurp.llrp", llrp)
    got = []
    reader = LlrpReader("10.0.0.9")
    reader.start(got.append)
    reader.stop()
    assert seen["addr"] == ("10.0.0.9", 5084) and seen["closed"]
    assert seen["config"]["impinj_tag_content_selector"]["EnableRFPhaseAngle"] is True
    assert got[0].phase_rad[0] == pytest.approx(math.pi) and got[0].t[0] == 2.0
