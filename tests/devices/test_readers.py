"""The vendor readers against stand-ins of their libraries, and reader faults ending a scan.

The readers' radios cannot run here, so python-mercuryapi and sllurp are
replaced by stand-ins that follow their real APIs, read from their sources
(python-mercuryapi 0.5: ``enable_exception_handler`` called with the error's
text; sllurp 3: ``LLRPReaderClient`` with state, tag-report and disconnected
callbacks, ``llrp.capabilities`` as decoded from GET_READER_CAPABILITIES).
"""

import math
import re
import sys
import threading
import time
import types

import numpy as np
import pytest

from rlsar.config import ReaderConfig, Settings
from rlsar.devices.grbl import GrblTrack
from rlsar.devices.grbl_emulator import GrblEmulator
from rlsar.devices.llrp import LlrpReader, hop_table_khz
from rlsar.devices.readers import SimReader
from rlsar.devices.scanner import HardwareScanner, ScanAborted
from rlsar.devices.thingmagic import ThingMagicReader
from rlsar.errors import ReaderError
from rlsar.records import Move, Scene, SceneTag, read_reads

# A Speedway R420's FCC hop table (firmware 4.8.3.240), in ChannelIndex order 1…50 [kHz]
R420_HOP_TABLE_KHZ = [
    912750, 926250, 919250, 908250, 918750, 905750, 917250, 911750, 914250, 919750, 923750, 927250,
    926750, 909250, 922250, 904750, 915750, 922750, 903750, 909750, 903250, 902750, 907750, 907250,
    913750, 905250, 917750, 916750, 925250, 918250, 925750, 906750, 910750, 910250, 904250, 920250,
    916250, 908750, 906250, 921750, 914750, 913250, 921250, 912250, 911250, 924250, 915250, 924750,
    920750, 923250]


def r420_capabilities(manufacturer=25882):
    """GET_READER_CAPABILITIES_RESPONSE as sllurp 3 decodes it (llrp_proto.py's Param_struct)."""
    return {
        "GeneralDeviceCapabilities": {"MaxNumberOfAntennaSupported": 4,
                                      "DeviceManufacturerName": manufacturer, "ModelName": 2001002,
                                      "ReaderFirmwareVersion": b"4.8.3.240"},
        "RegulatoryCapabilities": {"UHFBandCapabilities": {
            "TransmitPowerLevelTableEntry": [{"Index": 1, "TransmitPowerValue": 1000},
                                             {"Index": 81, "TransmitPowerValue": 3000}],
            "FrequencyInformation": {"Hopping": True, "FrequencyHopTable": [
                {"HopTableId": 1, "NumHops": 50, "Frequency": R420_HOP_TABLE_KHZ}]},
        }},
    }


class StandInLlrpClient:
    """sllurp 3's LLRPReaderClient as the driver uses it; :meth:`connect` plays the reader's side."""

    STATE_CONNECTED, STATE_INVENTORYING = 3, 18
    last = None

    def __init__(self, host, port, config, *, capabilities=None, refuse_extensions=False):
        self.host, self.port, self.config = host, port, config
        self.llrp = types.SimpleNamespace(capabilities=capabilities or r420_capabilities())
        self.refuse_extensions = refuse_extensions
        self.state_cbs, self.report_cbs, self.disconnect_cbs = {}, [], []
        StandInLlrpClient.last = self

    def add_tag_report_callback(self, cb):
        self.report_cbs.append(cb)

    def add_state_callback(self, state, cb):
        self.state_cbs.setdefault(state, []).append(cb)

    def add_disconnected_callback(self, cb):
        self.disconnect_cbs.append(cb)

    def connect(self):
        def setup():  # sllurp's main loop thread: extensions, capabilities, config, inventory
            if self.refuse_extensions:  # ENABLE_IMPINJ_EXTENSIONS failed: sllurp hangs up
                self.drop()
                return
            for cb in self.state_cbs.get(self.STATE_CONNECTED, []):
                cb(self, self.STATE_CONNECTED)
            for cb in self.state_cbs.get(self.STATE_INVENTORYING, []):
                cb(self, self.STATE_INVENTORYING)
        threading.Thread(target=setup, daemon=True).start()

    def report(self, reports):
        for cb in self.report_cbs:
            cb(self, reports)

    def drop(self):
        for cb in self.disconnect_cbs:
            cb(self)

    def disconnect(self, timeout=0):
        self.closed = True


def install_sllurp(monkeypatch, **client_kwargs):
    class Config:
        def __init__(self, d):
            self.__dict__.update(d)

    def client(host, port, config):
        return StandInLlrpClient(host, port, config, **client_kwargs)

    state = types.SimpleNamespace(STATE_CONNECTED=3, STATE_INVENTORYING=18)
    llrp = types.SimpleNamespace(LLRPReaderConfig=Config, LLRPReaderClient=client, LLRPReaderState=state)
    monkeypatch.setitem(sys.modules, "sllurp", types.SimpleNamespace(llrp=llrp))
    monkeypatch.setitem(sys.modules, "sllurp.llrp", llrp)


def test_the_hop_table_comes_from_the_capabilities_in_the_readers_order():
    assert hop_table_khz(r420_capabilities())[2] == 919250  # index 3, not 903.75 MHz


def test_llrp_reads_are_mapped_through_the_readers_own_hop_table(monkeypatch):
    install_sllurp(monkeypatch)
    got = []
    reader = LlrpReader("10.0.0.9")
    reader.start(got.append)
    indices = [1, 3, 19, 50]
    StandInLlrpClient.last.report([
        {"EPC": b"e2801160600002", "ChannelIndex": k, "ImpinjRFPhaseAngle": 1024,
         "ImpinjPeakRSSI": -5525, "FirstSeenTimestampUTC": 1700000000500000 + k, "AntennaID": 2}
        for k in indices])
    reads = got[0]
    assert list(reads.frequency_hz) == [912.75e6, 919.25e6, 903.75e6, 923.25e6]
    assert reads.phase_rad[0] == pytest.approx(math.pi / 2) and reads.rssi_dbm[0] == -55.25
    assert reads.t[0] == pytest.approx(1700000000.5) and reads.antenna[0] == 2
    cfg = StandInLlrpClient.last.config
    assert cfg.impinj_tag_content_selector["EnableRFPhaseAngle"] is True
    assert any("919250" in line or "50 channels" in line for line in reader.describe())
    reader.stop()


def test_an_unknown_channel_index_is_a_fault_not_a_guess(monkeypatch):
    install_sllurp(monkeypatch)
    faults = []
    reader = LlrpReader("10.0.0.9")
    reader.start(lambda r: None, faults.append)
    StandInLlrpClient.last.report([{"EPC": b"ab", "ChannelIndex": 51, "ImpinjRFPhaseAngle": 1,
                                    "PeakRSSI": -60}])
    assert faults == ["LLRP reader 10.0.0.9:5084: channel index 51 is not in its hop table (1–50)"]
    reader.stop()


def test_fixed_channels_are_chosen_from_the_readers_table(monkeypatch):
    install_sllurp(monkeypatch)
    reader = LlrpReader("10.0.0.9", config=ReaderConfig(channels_khz=(919250.0, 903750.0)))
    reader.start(lambda r: None)
    assert StandInLlrpClient.last.config.frequencies["ChannelList"] == [3, 19]
    reader.stop()
    reader = LlrpReader("10.0.0.9", config=ReaderConfig(channels_khz=(915000.0,)))
    with pytest.raises(ReaderError, match=r"channels_khz: 915000 kHz is not in the reader's hop table"):
        reader.start(lambda r: None)


def test_a_reader_without_impinjs_phase_extension_is_refused_at_connect(monkeypatch):
    install_sllurp(monkeypatch, capabilities=r420_capabilities(manufacturer=1234))
    with pytest.raises(ReaderError, match=r"manufacturer 1234 .* is not Impinj.*no phase, no hologram"):
        LlrpReader("10.0.0.9").start(lambda r: None)
    install_sllurp(monkeypatch, refuse_extensions=True)
    with pytest.raises(ReaderError, match=r"ENABLE_IMPINJ_EXTENSIONS.*no phase, no hologram"):
        LlrpReader("10.0.0.9").start(lambda r: None)


def test_llrp_reports_without_phase_are_a_fault(monkeypatch):
    install_sllurp(monkeypatch)
    faults = []
    reader = LlrpReader("10.0.0.9")
    reader.start(lambda r: None, faults.append)
    StandInLlrpClient.last.report([{"EPC": b"ab", "ChannelIndex": 1, "PeakRSSI": -60}])
    assert "carry no ImpinjRFPhaseAngle" in faults[0]
    reader.stop()


def test_thingmagic_reads_convert_to_spec_units():
    tag = types.SimpleNamespace(epc=b"E2000017221101441890A001", rssi=-61, phase=90,
                                frequency=915250, timestamp=1700000000.25, antenna=1)
    reads = ThingMagicReader("tmr:///dev/null").convert(tag)
    assert reads.epc[0] == "E2000017221101441890A001" and reads.frequency_hz[0] == 915.25e6
    assert reads.phase_rad[0] == pytest.approx(math.pi / 2) and reads.rssi_dbm[0] == -61


class StandInMercuryReader:
    """python-mercuryapi's Reader as the driver uses it; reads stream from a thread of its own."""

    last = None

    def __init__(self, uri):
        self.uri, self.calls, self.handler = uri, {}, None
        self.streaming = threading.Event()
        StandInMercuryReader.last = self

    def set_region(self, r):
        self.calls["region"] = r

    def set_hop_table(self, t):
        self.calls["hop"] = t

    def set_read_plan(self, ants, proto, read_power):
        self.calls["plan"] = (ants, proto, read_power)

    def enable_exception_handler(self, cb):
        self.handler = cb

    def start_reading(self, cb):
        assert self.handler is not None, "the exception handler must come before start_reading"
        self.streaming.set()

        def stream():
            while self.streaming.is_set():
                cb(types.SimpleNamespace(epc=b"ABCD", rssi=-50, phase=45, frequency=915250,
                                         timestamp=time.time(), antenna=1))
                time.sleep(0.01)
        threading.Thread(target=stream, daemon=True).start()

    def stop_reading(self):
        self.streaming.clear()

    def get_model(self):
        return "M6e"


@pytest.fixture
def mercury(monkeypatch):
    monkeypatch.setitem(sys.modules, "mercury", types.SimpleNamespace(Reader=StandInMercuryReader))


def test_thingmagic_driver_registers_its_exception_handler_and_converts(mercury):
    got = []
    reader = ThingMagicReader("tmr:///dev/ttyACM0", ReaderConfig(phase_sign=-1))
    reader.start(got.append)
    time.sleep(0.05)
    assert reader.describe()[0] == "model: M6e"
    reader.stop()
    calls = StandInMercuryReader.last.calls
    assert calls["hop"] == [915250] and calls["plan"] == ([1], "GEN2", 3000)
    assert got[0].epc[0] == "ABCD" and got[0].phase_rad[0] == pytest.approx(math.pi * 3 / 4)


# -------------------------------------------------------------- faults end the scan
SCENE = Scene((SceneTag("A1", 0.3, 0.3, 0.6),))


@pytest.fixture
def track():
    emu = GrblEmulator(time_scale=10.0).start()
    t = GrblTrack(emu.port_url, Settings().track)
    t.connect()
    yield t
    emu.stop()


def _scan_until_fault(track, reader, tmp_path, **kwargs):
    scanner = HardwareScanner(track, reader, record=tmp_path, **kwargs)
    moves = [Move(0.6, 0.0, 3000), Move(0.6, 0.6, 3000), Move(0.0, 0.6, 3000), Move(0.0, 0.0, 3000)]
    started = time.monotonic()
    with pytest.raises(ScanAborted) as aborted:
        scanner.scan(moves)
    message = str(aborted.value)
    assert "\n" not in message and time.monotonic() - started < 20
    kept = read_reads(tmp_path / "measurements.csv")
    assert len(kept) == len(aborted.value.log.reads) > 0  # every read so far is on disk
    return message


def test_a_thingmagic_exception_ends_the_scan_with_one_line(mercury, track, tmp_path):
    reader = ThingMagicReader("tmr:///dev/ttyACM0")
    threading.Timer(1.0, lambda: StandInMercuryReader.last.handler("Timeout")).start()
    message = _scan_until_fault(track, reader, tmp_path)
    assert message == ("scan stopped: ThingMagic reader tmr:///dev/ttyACM0: Timeout (track held and "
                       "grbl's buffer cleared)")


def test_an_llrp_disconnect_ends_the_scan_with_one_line(monkeypatch, track, tmp_path):
    install_sllurp(monkeypatch)
    reader = LlrpReader("10.0.0.9")

    def reads_then_drop():
        client = StandInLlrpClient.last
        for k in range(20):
            client.report([{"EPC": b"ab", "ChannelIndex": 1 + k % 50, "ImpinjRFPhaseAngle": 7 * k,
                            "PeakRSSI": -60, "FirstSeenTimestampUTC": int(time.time() * 1e6)}])
            time.sleep(0.02)
        client.drop()
    threading.Timer(0.3, reads_then_drop).start()
    message = _scan_until_fault(track, reader, tmp_path)
    assert message == ("scan stopped: LLRP reader 10.0.0.9:5084 disconnected (track held and grbl's "
                       "buffer cleared)")


class GoesSilent(SimReader):
    """The simulated reader, until its radio dies after ``after_s`` (the link stays up)."""

    def __init__(self, *args, after_s, **kwargs):
        super().__init__(*args, **kwargs)
        self.dies_at = time.time() + after_s

    def observe(self, t, x, y):
        if time.time() < self.dies_at:
            super().observe(t, x, y)


def test_a_reader_gone_silent_where_it_read_before_ends_the_scan(track, tmp_path):
    settings = Settings().replace("sim", read_rate_hz=200.0)
    reader = GoesSilent(SCENE, settings, rng=np.random.default_rng(0), after_s=1.5)
    message = _scan_until_fault(track, reader, tmp_path, silence_s=1.0)
    assert re.match(r"scan stopped: the reader went silent: no read for \d+\.\d s while the antenna "
                    r"passed \(\d\.\d\d, \d\.\d\d\) m", message)
    assert "where it read tags before ([reader] silence_s = 1)" in message
