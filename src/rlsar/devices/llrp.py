"""An Impinj reader over LLRP through sllurp 3 (GPL-3.0, the ``rlsar[llrp]`` extra).

LLRP reports a read's channel as ``ChannelIndex``: the k-th entry (1-based) of
the reader's own FrequencyHopTable from GET_READER_CAPABILITIES, in the
reader's order, not the k-th channel in ascending order (on a Speedway R420,
index 3 is 919.25 MHz). The table is read from the reader at connect and every
read is mapped through it; an index outside it is an error, never a guess.
Phase needs Impinj's extension (``ImpinjRFPhaseAngle``): a reader without it
is refused at connect. The client API used is sllurp 3's ``LLRPReaderClient``
(``add_tag_report_callback``, ``add_state_callback``,
``add_disconnected_callback``, ``connect``, ``disconnect``, ``llrp.capabilities``).
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Sequence
from typing import Any

from rlsar.config import ReaderConfig
from rlsar.devices.readers import FaultCallback, ReadsCallback, epc_text
from rlsar.errors import ReaderError, optional_import
from rlsar.records import Reads

IMPINJ_PEN = 25882  # Impinj's IANA enterprise number, the DeviceManufacturerName of its readers
CONNECT_TIMEOUT_S = 10.0  # [s] from connect to inventorying
PHASE_STEPS = 4096  # ImpinjRFPhaseAngle: 0–4095 is 0–2π


def hop_table_khz(capabilities: dict[str, Any], hop_table_id: int = 1) -> list[int]:
    """The reader's channel table [kHz] in ChannelIndex order, from its capabilities.

    A hopping reader has FrequencyHopTable entries (one per HopTableId); a
    fixed-frequency one a FixedFrequencyTable, which ChannelIndex then indexes.
    """
    try:
        info = capabilities["RegulatoryCapabilities"]["UHFBandCapabilities"]["FrequencyInformation"]
    except (KeyError, TypeError):
        raise ReaderError("its capabilities carry no FrequencyInformation") from None
    tables = info.get("FrequencyHopTable") or []
    if isinstance(tables, dict):
        tables = [tables]
    for table in tables:
        if int(table.get("HopTableId", 0)) == hop_table_id:
            return [int(f) for f in table.get("Frequency", [])]
    fixed = info.get("FixedFrequencyTable")
    if fixed and fixed.get("Frequency"):
        return [int(f) for f in fixed["Frequency"]]
    ids = [t.get("HopTableId") for t in tables]
    raise ReaderError(f"it has no hop table {hop_table_id} (it has {ids or 'none'})")


def require_phase_extension(capabilities: dict[str, Any]) -> None:
    """Refuse a reader that is not Impinj's: without ImpinjRFPhaseAngle there is no hologram."""
    gdc = capabilities.get("GeneralDeviceCapabilities", {})
    maker = gdc.get("DeviceManufacturerName")
    if maker != IMPINJ_PEN:
        raise ReaderError(
            f"manufacturer {maker} (model {gdc.get('ModelName')}) is not Impinj: no Impinj phase "
            f"extension (ImpinjRFPhaseAngle): no phase, no hologram; use an Impinj reader or a "
            f"ThingMagic one (tmr://)")


def channel_indices(table_khz: Sequence[int], wanted_khz: Sequence[float]) -> list[int]:
    """The 1-based ChannelIndex of each wanted channel [kHz] in the reader's table."""
    indices = []
    for khz in wanted_khz:
        if int(khz) not in table_khz:
            raise ReaderError(f"reader.channels_khz: {khz:g} kHz is not in the reader's hop table "
                              f"({', '.join(str(k) for k in table_khz)} kHz)")
        indices.append(list(table_khz).index(int(khz)) + 1)
    return indices


class LlrpReader:
    """An Impinj reader over LLRP, with Impinj's phase and RSSI extensions.

    Args:
        host: reader address.
        port: LLRP port.
        config: ``[reader]``: fixed channels (from the reader's table) and phase sign.
        antennas: antenna ports to use.
        hop_table_id: the hop table to read (1 on single-region readers).
    """

    def __init__(self, host: str, port: int = 5084, config: ReaderConfig | None = None, *,
                 antennas: Sequence[int] = (1,), hop_table_id: int = 1) -> None:
        config = config or ReaderConfig()
        self.host, self.port = host, port
        self.antennas = list(antennas)
        self.hop_table_id = hop_table_id
        self.fixed_khz = list(config.channels_khz)
        self.phase_sign = config.phase_sign
        self.hop_table_khz: list[int] = []  # from the reader's capabilities, at connect
        self.capabilities: dict[str, Any] = {}
        self._client: Any = None
        self._on_reads: ReadsCallback | None = None
        self._on_fault: FaultCallback | None = None
        self._ready = threading.Event()
        self._failed = threading.Event()
        self._error: str | None = None
        self._stopping = False

    @property
    def name(self) -> str:
        """How messages name this reader."""
        return f"LLRP reader {self.host}:{self.port}"

    def convert(self, reports: Sequence[dict[str, Any]]) -> Reads:
        """LLRP tag reports (sllurp dicts) in rlsar units.

        ``ChannelIndex`` k is the k-th entry of the reader's hop table;
        ``ImpinjRFPhaseAngle`` 0–4095 is 0–2π and grows with distance (times
        ``phase_sign``); ``ImpinjPeakRSSI`` is dBm × 100 (``PeakRSSI`` whole dBm
        otherwise); ``FirstSeenTimestampUTC`` is in microseconds.

        Raises:
            ReaderError: a channel index outside the table, or reports without phase.
        """
        if not self.hop_table_khz:
            raise ReaderError(f"{self.name}: reads arrived before its hop table was known")
        cols: dict[str, list] = {k: [] for k in ("t", "epc", "rssi", "phase", "freq", "ant")}
        without_phase = 0
        for r in reports:
            if "ImpinjRFPhaseAngle" not in r:
                without_phase += 1
                continue
            index = int(r.get("ChannelIndex", 0))
            if not 1 <= index <= len(self.hop_table_khz):
                raise ReaderError(f"{self.name}: channel index {index} is not in its hop table "
                                  f"(1–{len(self.hop_table_khz)})")
            rssi = r["ImpinjPeakRSSI"] / 100.0 if "ImpinjPeakRSSI" in r else float(r["PeakRSSI"])
            ts = r.get("FirstSeenTimestampUTC") or r.get("LastSeenTimestampUTC")
            cols["t"].append(float(ts) / 1e6 if ts is not None else time.time())
            cols["epc"].append(epc_text(r.get("EPC") or r.get("EPC-96")))
            cols["rssi"].append(rssi)
            angle = 2 * math.pi * (int(r["ImpinjRFPhaseAngle"]) % PHASE_STEPS) / PHASE_STEPS
            cols["phase"].append((self.phase_sign * angle) % (2 * math.pi))
            cols["freq"].append(self.hop_table_khz[index - 1] * 1e3)
            cols["ant"].append(int(r.get("AntennaID", 1)))
        if reports and without_phase == len(reports):
            raise ReaderError(f"{self.name}: tag reports carry no ImpinjRFPhaseAngle (Impinj's phase "
                              f"extension is off or missing): no phase, no hologram")
        return Reads.from_columns(cols["t"], cols["epc"], cols["rssi"], cols["phase"],
                                  cols["freq"], cols["ant"])

    def start(self, on_reads: ReadsCallback, on_fault: FaultCallback | None = None) -> None:
        """Connect, check the phase extension, read the hop table, and wait for the inventory.

        Raises:
            ReaderError: one line, when the reader cannot give phase on the configured channels.
        """
        llrp = optional_import("sllurp.llrp", "the LLRP reader (GPL-3.0)")
        LLRPReaderClient, LLRPReaderConfig, LLRPReaderState = (
            llrp.LLRPReaderClient, llrp.LLRPReaderConfig, llrp.LLRPReaderState)
        self._on_reads, self._on_fault = on_reads, on_fault
        self._ready.clear()
        self._failed.clear()
        self._error, self._stopping = None, False
        # key names as sllurp 3's LLRPReaderConfig takes them (its own inventory verb)
        config = LLRPReaderConfig({
            "antennas": self.antennas, "report_every_n_tags": 1, "start_inventory": True,
            "frequencies": {"HopTableId": self.hop_table_id, "ChannelList": [1], "Automatic": False},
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
            self._client.add_state_callback(LLRPReaderState.STATE_CONNECTED, self._on_capabilities)
            self._client.add_state_callback(LLRPReaderState.STATE_INVENTORYING,
                                            lambda *_: self._ready.set())
            self._client.add_disconnected_callback(self._on_disconnected)
            self._client.connect()
        except Exception as exc:
            raise ReaderError(f"{self.name}: {exc}") from None
        end = time.monotonic() + CONNECT_TIMEOUT_S
        while not (self._ready.is_set() or self._failed.is_set()) and time.monotonic() < end:
            self._failed.wait(0.05)
        if self._failed.is_set() or not self._ready.is_set():
            error = self._error or f"{self.name}: no inventory within {CONNECT_TIMEOUT_S:g} s"
            self.stop()
            raise ReaderError(error)

    def _on_capabilities(self, client: Any, _state: Any) -> None:
        """Capabilities are in: refuse a reader without phase, learn the table, fix channels."""
        try:
            self.capabilities = dict(client.llrp.capabilities)
            require_phase_extension(self.capabilities)
            self.hop_table_khz = hop_table_khz(self.capabilities, self.hop_table_id)
            if self.fixed_khz:
                client.config.frequencies = {
                    "HopTableId": self.hop_table_id, "Automatic": False,
                    "ChannelList": channel_indices(self.hop_table_khz, self.fixed_khz)}
        except ReaderError as exc:
            self._error = f"{self.name}: {exc}"
            self._failed.set()

    def _on_disconnected(self, _client: Any) -> None:
        if self._stopping:
            return
        if not self._ready.is_set():  # during setup: refused extensions, or the link dropped
            self._error = self._error or (
                f"{self.name} dropped the connection during setup; a reader without Impinj's "
                f"extensions refuses them (ENABLE_IMPINJ_EXTENSIONS): no phase, no hologram")
            self._failed.set()
        elif self._on_fault is not None:
            self._on_fault(f"{self.name} disconnected")

    def _on_report(self, _client: Any, reports: Sequence[dict[str, Any]]) -> None:
        if self._on_reads is None:
            return
        try:
            reads = self.convert(reports)
        except ReaderError as exc:  # on sllurp's thread: a fault, never a silent loss
            if self._on_fault is not None:
                self._on_fault(str(exc))
            return
        if len(reads):
            self._on_reads(reads)

    def describe(self) -> list[str]:
        """Model, firmware, hop table, power levels and antennas from the capabilities."""
        caps = self.capabilities
        if not caps:
            return []
        gdc = caps.get("GeneralDeviceCapabilities", {})
        firmware = gdc.get("ReaderFirmwareVersion", b"")
        if isinstance(firmware, bytes | bytearray):
            firmware = firmware.decode("ascii", "replace")
        band = caps.get("RegulatoryCapabilities", {}).get("UHFBandCapabilities", {})
        powers = band.get("TransmitPowerLevelTableEntry") or []
        top = max((p.get("TransmitPowerValue", 0) for p in powers), default=None)
        table = self.hop_table_khz
        return [f"model: manufacturer {gdc.get('DeviceManufacturerName')}, model "
                f"{gdc.get('ModelName')}, firmware {firmware}",
                f"hop table {self.hop_table_id}: {len(table)} channels, index 1 = {table[0]} kHz, "
                f"{min(table)}–{max(table)} kHz" if table else "hop table: none",
                f"power: up to {top / 100:g} dBm" if top else "power: unknown",
                f"antennas: {self.antennas} of {gdc.get('MaxNumberOfAntennaSupported')}"]

    def stop(self) -> None:
        """Disconnect."""
        self._stopping = True
        if self._client is not None:
            try:
                self._client.disconnect()
            except Exception:
                pass
            self._client = None
        self._on_reads = self._on_fault = None
