"""RFID readers behind one interface: ThingMagic (Mercury API), Impinj over LLRP, and `sim`.

A reader is started with a callback that receives :class:`~rlsar.records.Reads`
batches, already in rlsar units and phase convention (docs/formats.md), timestamped on the
host clock. The vendor libraries are optional extras imported where used:
``rlsar[thingmagic]`` (python-mercuryapi) and ``rlsar[llrp]`` (sllurp, GPL-3.0).
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable, Sequence
from typing import Any, Protocol, runtime_checkable
from urllib.parse import urlparse

import numpy as np

from rlsar.config import Settings
from rlsar.errors import ReaderError
from rlsar.records import Reads, Scene
from rlsar.sim.radio import FCC_CHANNELS_HZ

ReadsCallback = Callable[[Reads], None]


class Reader(Protocol):
    """Anything that streams tag reads to a callback while started."""

    def start(self, on_reads: ReadsCallback) -> None:
        """Begin reading; ``on_reads`` may be called from another thread."""

    def stop(self) -> None:
        """Stop reading (idempotent)."""


@runtime_checkable
class PositionFedReader(Protocol):
    """A reader that must be told where the antenna is (the hardware-in-the-loop ``sim``)."""

    def observe(self, t: float, x: float, y: float) -> None:
        """A feedback row of the track: time [s] and antenna (x, y) [m]."""


def _epc_text(epc: Any) -> str:
    if isinstance(epc, bytes | bytearray):
        text = epc.decode("ascii", "replace")
        if all(c in "0123456789abcdefABCDEF" for c in text):
            return text.upper()
        return epc.hex().upper()
    return str(epc).upper()


class ThingMagicReader:
    """A ThingMagic M6e (or other Mercury API reader), thesis §4.1.

    Args:
        uri: Mercury URI, e.g. ``tmr:///dev/ttyACM0``.
        hop_table_khz: channels [kHz]; one entry fixes the frequency (915,250 kHz default).
        region: Mercury region name.
        read_power_cdbm: transmit power [centi-dBm].
        antenna: antenna port.
        phase_sign: +1 when the reader's phase grows with distance (docs/formats.md), −1 otherwise.
    """

    def __init__(self, uri: str, *, hop_table_khz: Sequence[int] = (915250,), region: str = "NA2",
                 read_power_cdbm: int = 3000, antenna: int = 1, phase_sign: int = 1) -> None:
        self.uri = uri
        self.hop_table_khz = list(hop_table_khz)
        self.region = region
        self.read_power_cdbm = read_power_cdbm
        self.antenna = antenna
        self.phase_sign = phase_sign
        self._reader = None
        self._on_reads: ReadsCallback | None = None

    def start(self, on_reads: ReadsCallback) -> None:
        """Connect and start asynchronous reading."""
        try:
            import mercury
        except ImportError as exc:
            raise ReaderError(
                f"the ThingMagic reader needs the thingmagic extra: pip install 'rlsar[thingmagic]' "
                f"({exc})") from None
        self._on_reads = on_reads
        try:
            self._reader = mercury.Reader(self.uri)
            self._reader.set_region(self.region)
            self._reader.set_hop_table(self.hop_table_khz)
            self._reader.set_read_plan([self.antenna], "GEN2", read_power=self.read_power_cdbm)
            self._reader.start_reading(self._on_tag)
        except Exception as exc:
            raise ReaderError(f"ThingMagic reader {self.uri}: {exc}") from None

    def convert(self, tag: Any) -> Reads:
        """One Mercury tag read in rlsar units: degrees 0–180 → rad, kHz → Hz."""
        phase = math.radians(float(tag.phase)) * self.phase_sign
        return Reads.from_columns([float(tag.timestamp)], [_epc_text(tag.epc)], [float(tag.rssi)],
                                  [phase % math.pi], [float(tag.frequency) * 1e3],
                                  [int(getattr(tag, "antenna", self.antenna))])

    def _on_tag(self, tag: Any) -> None:
        if self._on_reads is not None:
            self._on_reads(self.convert(tag))

    def stop(self) -> None:
        """Stop reading."""
        if self._reader is not None:
            try:
                self._reader.stop_reading()
            except Exception:
                pass
            self._reader = None


class LlrpReader:
    """An Impinj (or other LLRP) reader through sllurp, with Impinj's phase and RSSI extensions.

    Args:
        host: reader address.
        port: LLRP port.
        antennas: antenna ports to use.
        channels_hz: the hop table; LLRP ``ChannelIndex`` k (1-based) is ``channels_hz[k - 1]``.
    """

    def __init__(self, host: str, port: int = 5084, *, antennas: Sequence[int] = (1,),
                 channels_hz: Sequence[float] = tuple(FCC_CHANNELS_HZ)) -> None:
        self.host = host
        self.port = port
        self.antennas = list(antennas)
        self.channels_hz = list(channels_hz)
        self._client = None
        self._on_reads: ReadsCallback | None = None

    def convert(self, reports: Sequence[dict[str, Any]]) -> Reads:
        """LLRP tag reports (sllurp dicts) in rlsar units.

        ``ImpinjRFPhaseAngle`` 0–4095 is 0–2π and grows with distance;
        ``ImpinjPeakRSSI`` is dBm × 100 (``PeakRSSI`` whole dBm otherwise);
        ``FirstSeenTimestampUTC`` is in microseconds.
        """
        cols: dict[str, list] = {k: [] for k in ("t", "epc", "rssi", "phase", "freq", "ant")}
        for r in reports:
            if "ImpinjRFPhaseAngle" not in r:
                continue  # without phase a read cannot enter a hologram
            index = int(r.get("ChannelIndex", 1))
            if not 1 <= index <= len(self.channels_hz):
                raise ReaderError(f"LLRP report: channel index {index} is outside the hop table")
            rssi = r["ImpinjPeakRSSI"] / 100.0 if "ImpinjPeakRSSI" in r else float(r["PeakRSSI"])
            ts = r.get("FirstSeenTimestampUTC") or r.get("LastSeenTimestampUTC")
            cols["t"].append(float(ts) / 1e6 if ts is not None else time.time())
            cols["epc"].append(_epc_text(r.get("EPC") or r.get("EPC-96")))
            cols["rssi"].append(rssi)
            cols["phase"].append(2 * math.pi * (int(r["ImpinjRFPhaseAngle"]) % 4096) / 4096)
            cols["freq"].append(self.channels_hz[index - 1])
            cols["ant"].append(int(r.get("AntennaID", 1)))
        return Reads.from_columns(cols["t"], cols["epc"], cols["rssi"], cols["phase"],
                                  cols["freq"], cols["ant"])

    def start(self, on_reads: ReadsCallback) -> None:
        """Connect and start the inventory."""
        try:
            from sllurp.llrp import LLRPReaderClient, LLRPReaderConfig
        except ImportError as exc:
            raise ReaderError(f"the LLRP reader needs the llrp extra (GPL-3.0): "
                              f"pip install 'rlsar[llrp]' ({exc})") from None
        self._on_reads = on_reads
        # key names as sllurp 3's LLRPReaderConfig takes them (its own inventory verb)
        config = LLRPReaderConfig({
            "antennas": self.antennas, "report_every_n_tags": 1, "start_inventory": True,
            "tag_content_selector": {
                "EnableROSpecID": False, "EnableSpecIndex": False,
                "EnableInventoryParameterSpecID": False, "EnableAntennaID": True,
                "EnableChannelIndex": True, "EnablePeakRSSI": True,
                "EnableFirstSeenTimestamp": True, "EnableLastSeenTimestamp": False,
                "EnableTagSeenCount": True, "EnableAccessSpecID": False,
                "C1G2EPCMemorySelector": {"EnableCRC": False, "EnablePCBits": False},
            },
            "impinj_tag_content_selector": {"EnableRFPhaseAngle": True, "EnablePeakRSSI": True,
                                            "EnableRFDopplerFrequency": False},
        })
        try:
            self._client = LLRPReaderClient(self.host, self.port, config)
            self._client.add_tag_report_callback(self._on_report)
            self._client.connect()
        except Exception as exc:
            raise ReaderError(f"LLRP reader {self.host}:{self.port}: {exc}") from None

    def _on_report(self, _reader: Any, reports: Sequence[dict[str, Any]]) -> None:
        if self._on_reads is not None:
            reads = self.convert(reports)
            if len(reads):
                self._on_reads(reads)

    def stop(self) -> None:
        """Disconnect."""
        if self._client is not None:
            try:
                self._client.disconnect()
            except Exception:
                pass
            self._client = None


class SimReader:
    """The simulator's reader driven by the real track's position feed (hardware in the loop).

    The hardware scanner passes every feedback row to :meth:`observe`; the
    reads between two rows are simulated along the straight line joining
    them, on the host clock, and delivered to the callback.
    """

    def __init__(self, scene: Scene, settings: Settings, *, rng: np.random.Generator) -> None:
        from rlsar.sim.scanner import SimScanner

        self._sim = SimScanner(scene, settings, rng=rng)
        self._last: tuple[float, float, float] | None = None
        self._on_reads: ReadsCallback | None = None
        self._lock = threading.Lock()

    def start(self, on_reads: ReadsCallback) -> None:
        """Begin delivering reads."""
        self._on_reads = on_reads
        self._last = None

    def observe(self, t: float, x: float, y: float) -> None:
        """A feedback row of the real track: simulate the reads since the last one."""
        with self._lock:
            last, self._last = self._last, (t, x, y)
            if last is None or self._on_reads is None or t <= last[0]:
                return
            reads = self._sim.reads_on_path(np.array([last[0], t]),
                                            np.array([[last[1], last[2]], [x, y]]))
        if len(reads):
            self._on_reads(reads)

    def stop(self) -> None:
        """Stop delivering reads."""
        self._on_reads = None


def open_reader(url: str, *, scene: Scene | None, settings: Settings,
                rng: np.random.Generator) -> Reader:
    """A reader from its URL: ``sim``, ``tmr:///dev/ttyACM0`` (ThingMagic), ``llrp://host[:port]``."""
    if url == "sim":
        if scene is None:
            raise ReaderError("--reader sim needs --scene (the tags it simulates)")
        return SimReader(scene, settings, rng=rng)
    parsed = urlparse(url)
    if parsed.scheme == "tmr":
        return ThingMagicReader(url)
    if parsed.scheme == "llrp":
        return LlrpReader(parsed.hostname or "localhost", parsed.port or 5084)
    raise ReaderError(f"unknown reader {url!r} (use sim, tmr:///dev/…, or llrp://host[:port])")
