"""The settings' sections with the thesis defaults, each validated key by key (docs/config.md)."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

from rlsar.config.checks import _choice, _coordinate, _fraction, _positive, _span
from rlsar.config.sar import SarConfig
from rlsar.config.track import Span, TrackConfig
from rlsar.config.training import TrainConfig
from rlsar.errors import ConfigError

SPEED_OF_LIGHT = 299_792_458.0  # [m/s]
DEFAULT_MAX_STEPS = 20  # planner steps after τ_init before a session stops (thesis §6.1)


@dataclass(frozen=True)
class RegionConfig:
    """The localization volume (thesis §3.2.3, footnote 3)."""

    x: Span = _span(0.0, 3.0)  # [m]
    y: Span = _span(0.0, 2.0)  # [m]
    z: Span = _span(0.0, 1.6)  # [m]
    floor_z: float = 0.0  # [m] height of the floor that reflects (the world frame's z = 0)

    def check(self) -> None:
        """Raise ConfigError, naming the key, if a value is out of range."""
        for key in ("x", "y", "z"):
            _coordinate(f"region.{key}", *getattr(self, key))
        _coordinate("region.floor_z", self.floor_z)
        if not self.floor_z <= self.z[0]:
            raise ConfigError(f"region.floor_z: {self.floor_z} m is above the bottom of the region "
                              f"(region.z from {self.z[0]} m); tags stand on or above the floor")
        for key in ("x", "y", "z"):
            lo, hi = getattr(self, key)
            if hi < lo:
                raise ConfigError(f"region.{key}: upper bound {hi} is below lower bound {lo}")
        for key in ("x", "y"):  # a flat z is a floor; a flat x or y has no aperture across it
            lo, hi = getattr(self, key)
            if hi == lo:
                raise ConfigError(f"region.{key}: [{lo}, {hi}] has zero width; nothing can be "
                                  "localized in it")


@dataclass(frozen=True)
class GridConfig:
    """Hologram voxel size (thesis §3.2.3)."""

    dx: float = 0.1  # [m]
    dy: float = 0.1  # [m]
    dz: float = 0.2  # [m]

    def check(self) -> None:
        """Raise ConfigError, naming the key, if a value is out of range."""
        for key in ("dx", "dy", "dz"):
            _positive(f"grid.{key}", getattr(self, key))
            _coordinate(f"grid.{key}", getattr(self, key))


@dataclass(frozen=True)
class RadioConfig:
    """Carrier and phase convention of the reader (thesis §2.2.3, §4.1)."""

    frequency_hz: float = 915e6  # [Hz] the fixed carrier of the thesis
    phase_range: str = "pi"  # "pi" (ThingMagic M6e) or "2pi"

    def check(self) -> None:
        """Raise ConfigError, naming the key, if a value is out of range."""
        _positive("radio.frequency_hz", self.frequency_hz)
        _choice("radio.phase_range", self.phase_range, ("pi", "2pi"))

    @property
    def phase_period_rad(self) -> float:
        """P of the phase convention (docs/formats.md): the period the reported phase wraps at [rad]."""
        return math.pi if self.phase_range == "pi" else 2.0 * math.pi

    @property
    def wavelength_m(self) -> float:
        """Wavelength of the configured carrier [m]."""
        return SPEED_OF_LIGHT / self.frequency_hz


@dataclass(frozen=True)
class ReaderConfig:
    """The RFID reader on the carriage (thesis §4.1; docs/hardware.md)."""

    channels_khz: tuple[float, ...] = ()  # [kHz] fixed channels; empty: the reader's own hop table
    channel_offsets_rad: tuple[float, ...] = ()  # [rad] phase offset of each of channels_khz (doctor --scan)
    phase_sign: int = 1  # +1 when the reader's phase grows with distance, −1 when it falls
    silence_s: float = 10.0  # [s] no read this long where tags were read before is a reader fault

    def check(self) -> None:
        """Raise ConfigError, naming the key, if a value is out of range."""
        if self.phase_sign not in (1, -1):
            raise ConfigError(f"reader.phase_sign: must be 1 or -1, got {self.phase_sign}")
        _positive("reader.silence_s", self.silence_s)
        for khz in self.channels_khz:
            if not 840_000 <= khz <= 960_000:
                raise ConfigError(f"reader.channels_khz: {khz:g} kHz is outside UHF RFID's "
                                  f"840–960 MHz")
        if self.channel_offsets_rad and len(self.channel_offsets_rad) != len(self.channels_khz):
            raise ConfigError(f"reader.channel_offsets_rad: one offset per channel of "
                              f"reader.channels_khz ({len(self.channels_khz)}), got "
                              f"{len(self.channel_offsets_rad)}")


@dataclass(frozen=True)
class ConvergenceConfig:
    """Convergence criteria of thesis eq. 3.13 (every bound strict)."""

    cx: float = 0.3  # [m]
    cy: float = 0.3  # [m]
    cz: float = 0.6  # [m]
    dop: float = 0.008  # [1]
    box: str = "interval"  # what cx, cy, cz bound: "interval" (the thesis) or "region" (honest)
    patience: int = 0  # planner scans in a row without a newly localized tag that end the session (0: never)

    def check(self) -> None:
        """Raise ConfigError, naming the key, if a value is out of range."""
        for key in ("cx", "cy", "cz", "dop"):
            _positive(f"convergence.{key}", getattr(self, key))
        _choice("convergence.box", self.box, ("interval", "region"))
        if isinstance(self.patience, bool) or not isinstance(self.patience, int) or self.patience < 0:
            raise ConfigError(f"convergence.patience: must be a whole number of scans >= 0, "
                              f"got {self.patience!r}")


@dataclass(frozen=True)
class SimConfig:
    """The simulated track and reader (thesis §4.2); sources in docs/simulator.md.

    ``preset = "thesis"`` is the thesis-faithful simulator (one 915 MHz
    channel, no multipath); ``"realistic"`` turns on FCC frequency hopping and
    multipath unless ``hopping`` or ``multipath`` is given explicitly.
    """

    preset: str = "thesis"
    read_rate_hz: float = 400.0  # [reads/s] total, shared by the tags in the field (M6e: up to 750)
    feedback_hz: float = 10.0  # [Hz] position reports, a polled grbl status
    feedback_jitter_s: float = 0.002  # [s] standard deviation of the report times
    tx_power_dbm: float = 30.0  # [dBm] conducted, the FCC limit for a 6 dBi antenna
    reader_gain_dbi: float = 9.0  # [dBic] circular patch (MT-242025 class)
    beamwidth_deg: float = 70.0  # [deg] half-power beamwidth of the downward pattern
    sidelobe_db: float = -20.0  # [dB] floor of the pattern below its peak
    tag_gain_dbi: float = 2.0  # [dBi] dipole inlay
    polarization_loss_db: float = 3.0  # [dB] each way: circular reader, linear tag
    cable_loss_db: float = 1.0  # [dB] each way
    backscatter_loss_db: float = 20.0  # [dB] modulation loss and tag efficiency (calibrated)
    nlos_loss_db: float = 5.0  # [dB] each way through a shelf compartment (cardboard, wood, cloth)
    rssi_noise_db: float = 1.0  # [dB] standard deviation of the reported RSSI
    distance_noise_m: float = 0.015  # [m] n_r: uniform ±n_r on the distance (thesis §4.2)
    phase_noise_rad: float = 0.087  # [rad] reader phase noise, Gaussian σ (about 5°)
    hopping: bool = False  # 50 FCC channels 902.75–927.25 MHz with per-channel offsets
    dwell_s: float = 0.2  # [s] time on one channel when hopping
    multipath: bool = False  # floor reflection and shelf surfaces
    floor_reflection: float = 0.3  # amplitude reflection coefficient of the floor
    surface_reflection: float = 0.2  # amplitude reflection coefficient of furniture sides
    channels_khz: tuple[float, ...] = ()  # [kHz] the hop set when hopping; (): FCC's 50 channels
    # a tag within 0.5 m re-radiates what reaches it onto the tag read, with this amplitude
    # relative to the direct wave at λ/4 apart, falling as 1/distance (docs/simulator.md); 0: off
    tag_coupling: float = 0.0
    # [rad] a tag's phase changes with the angle θ it is seen at: φ += β (1 − cos θ), β drawn per
    # tag from a normal of this mean and the spread below (docs/simulator.md); 0, 0: off
    tag_tilt_phase_rad: float = 0.0
    tag_tilt_spread_rad: float = 0.0

    def check(self) -> None:
        """Raise ConfigError, naming the key, if a value is out of range."""
        _choice("sim.preset", self.preset, ("thesis", "realistic"))
        for key in ("read_rate_hz", "feedback_hz", "beamwidth_deg", "dwell_s"):
            _positive(f"sim.{key}", getattr(self, key))
        for key in ("feedback_jitter_s", "rssi_noise_db", "distance_noise_m", "phase_noise_rad",
                    "polarization_loss_db", "cable_loss_db", "backscatter_loss_db",
                    "nlos_loss_db"):
            if getattr(self, key) < 0:
                raise ConfigError(f"sim.{key}: must not be negative, got {getattr(self, key)}")
        if self.feedback_jitter_s * 4 >= 1.0 / self.feedback_hz:
            raise ConfigError(f"sim.feedback_hz, sim.feedback_jitter_s: the jitter "
                              f"({self.feedback_jitter_s:g} s) must be under a quarter of the report "
                              f"period 1/feedback_hz ({1.0 / self.feedback_hz:g} s)")
        for key in ("floor_reflection", "surface_reflection"):
            _fraction(f"sim.{key}", getattr(self, key))
        _fraction("sim.tag_coupling", self.tag_coupling)
        if not (abs(self.tag_tilt_phase_rad) <= 2 * math.pi and 0 <= self.tag_tilt_spread_rad
                <= 2 * math.pi):
            raise ConfigError(f"sim.tag_tilt_phase_rad, sim.tag_tilt_spread_rad: a phase within ±2π "
                              f"and a spread in [0, 2π], got {self.tag_tilt_phase_rad}, "
                              f"{self.tag_tilt_spread_rad}")
        for khz in self.channels_khz:
            if not 840_000 <= khz <= 960_000:
                raise ConfigError(f"sim.channels_khz: {khz:g} kHz is outside UHF RFID's 840–960 MHz")

    @staticmethod
    def preset_defaults(values: dict[str, Any]) -> dict[str, Any]:
        """Fill the keys a preset implies, leaving explicitly given keys alone."""
        if values.get("preset") == "realistic":
            values = {"hopping": True, "multipath": True, **values}
        return values


@dataclass(frozen=True)
class EdgeConfig:
    """The edge agent at the track (thesis §4.1; docs/hardware.md, "The lease")."""

    lease_s: float = 3.0  # [s] no word from the server this long mid-scan: the edge holds the track

    def check(self) -> None:
        """Raise ConfigError, naming the key, if the lease is shorter than two server heartbeats."""
        if not (math.isfinite(self.lease_s) and self.lease_s >= 2.0):
            raise ConfigError(f"edge.lease_s: must be at least 2 s (the server renews the lease "
                              f"every second), got {self.lease_s:g}")


@dataclass(frozen=True)
class SiteConfig:
    """Where a run happens: the store and the track, so one inventory can hold many of each."""

    store: str = "default"  # the store (site) name, as the inventory and its web map show it
    track: str = "default"  # the track's name within the store
    timezone: str = ""  # IANA name ("Europe/Berlin") the web map shows times in; "" = the viewer's
    reference_tags: str = ""  # a scene.json of the site's surveyed reference tags; "" = none
    reference_min_coverage: float = 0.8  # below this share held on them, every session warns

    def check(self) -> None:
        """Raise ConfigError, naming the key, if a name is empty or the time zone unknown."""
        for key in ("store", "track"):
            if not getattr(self, key).strip():
                raise ConfigError(f"site.{key}: must not be empty")
        if not 0 < self.reference_min_coverage <= 1:
            raise ConfigError(f"site.reference_min_coverage: must be in (0, 1], got "
                              f"{self.reference_min_coverage:g}")
        if self.timezone:
            from zoneinfo import ZoneInfo, ZoneInfoNotFoundError

            try:
                ZoneInfo(self.timezone)
            except (ZoneInfoNotFoundError, ValueError):
                raise ConfigError(f"site.timezone: {self.timezone!r} is not a time zone this "
                                  f"machine knows (an IANA name such as \"Europe/Berlin\", or \"\" "
                                  f"for the viewer's own)") from None


@dataclass(frozen=True)
class CameraConfig:
    """A depth camera on the antenna carriage, looking straight down (thesis §4.1, ch. 7).

    The offset is from the antenna's phase centre to the camera's optical
    centre, in the world frame; the image's top edge points to world +y.
    """

    offset_x_m: float = 0.0  # [m]
    offset_y_m: float = 0.1  # [m]
    offset_z_m: float = -0.05  # [m]
    voxel_m: float = 0.03  # [m] the accumulated cloud keeps one point per voxel
    max_depth_m: float = 4.0  # [m] farther returns are dropped

    def check(self) -> None:
        """Raise ConfigError, naming the key, if a value is out of range."""
        _positive("camera.voxel_m", self.voxel_m)
        _positive("camera.max_depth_m", self.max_depth_m)


@dataclass(frozen=True)
class Settings:
    """Every setting of one rlsar run; sections mirror the TOML tables."""

    track: TrackConfig = field(default_factory=TrackConfig)
    region: RegionConfig = field(default_factory=RegionConfig)
    grid: GridConfig = field(default_factory=GridConfig)
    radio: RadioConfig = field(default_factory=RadioConfig)
    reader: ReaderConfig = field(default_factory=ReaderConfig)
    sar: SarConfig = field(default_factory=SarConfig)
    convergence: ConvergenceConfig = field(default_factory=ConvergenceConfig)
    sim: SimConfig = field(default_factory=SimConfig)
    camera: CameraConfig = field(default_factory=CameraConfig)
    site: SiteConfig = field(default_factory=SiteConfig)
    edge: EdgeConfig = field(default_factory=EdgeConfig)
    train: TrainConfig = field(default_factory=TrainConfig)

    def check(self) -> None:
        """Raise ConfigError, naming the key, if a value is out of range or too costly."""
        for f in dataclasses.fields(self):
            getattr(self, f.name).check()
        if not self.track.antenna_z > self.region.z[1]:
            raise ConfigError(
                f"track.antenna_z: {self.track.antenna_z} m is not above the top of the region "
                f"(region.z up to {self.region.z[1]} m); the antenna must look down on every tag")
        from rlsar.config.budget import check_memory

        check_memory(self)

    def replace(self, section: str, **values: Any) -> Settings:
        """A copy with some keys of one section changed, validated."""
        current = getattr(self, section)
        updated = dataclasses.replace(self, **{section: dataclasses.replace(current, **values)})
        updated.check()
        return updated
