"""The settings' sections with the thesis defaults, each validated key by key (docs/config.md)."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

from rlsar.config.checks import _choice, _coordinate, _positive, _span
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
class SarConfig:
    """Preprocessing and hologram options (thesis §3.2.2–§3.2.4)."""

    combine: str = "clusters"  # "clusters" (thesis), "channels" or "coherent" (hopping readers)
    max_gap_wavelengths: float = 0.125  # gap that starts a new cluster, in λ (λ/8, §2.2.3)
    min_cluster_reads: int = 5  # clusters with fewer reads are dropped (§3.2.2)
    interval_db: float = -0.75  # confidence interval threshold below the peak [dB] (§3.2.4)
    interval_scale: str = "amplitude"  # "amplitude": 20·log10 P; "power": 10·log10 P
    refine: bool = False  # sub-voxel refinement of the peak on a finer local grid
    refine_factor: int = 5  # the refinement grid divides each voxel this many times
    refine_candidates: int = 1  # local maxima of P_m refined, highest first; the best refined one wins
    kernel: str = "fast"  # "fast" (numba) or "reference" (numpy)
    bin_wavelengths: float = 1 / 16  # reads within this much travel, in λ, enter eq. 3.8 as one sum; 0: off
    region_db: float = -0.75  # [dB] below the peak: the voxels the region encloses whole
    region_box: str = "voxels"  # the box the region scales: "voxels" of P_m, or "lobes" of the refinement
    region_level: float = 0.9  # coverage the reported region aims at (docs/pipeline.md, "Region")
    region_sigma: float = 0.473  # spread of the error over the interval's voxel box; 0.473: the box itself
    region_coherence: tuple[float, ...] = ()  # ascending coherence bin edges; () : one σ for all
    region_sigmas: tuple[float, ...] = ()  # σ per coherence bin, one more than the edges
    max_memory_mb: float = 4096.0  # [MiB] a configuration estimated to need more is refused
    floor_reflection: float = 0.0  # Γ of the floor image in the steering phase (docs/pipeline.md); 0: off
    floor_pattern_exponent: float = 0.0  # q of the reader antenna's cos^q power pattern in the floor image
    region_axis_factors: tuple[float, ...] = (1.0, 1.0, 1.0)  # σ's factor along x, y, z (three)
    region_margin_m: tuple[float, ...] = (0.0, 0.0, 0.0)  # [m] added to the region's half-sizes x, y, z
    region_source: str = "simulation"  # where the spread was fitted; calibrate site writes "site: …"
    # [MiB] the refinement's fine-grid sums kept between scans, over all tags; past it a tag's
    # are summed again from its kept reads at each estimate (slower, the same estimate)
    refine_cache_mb: float = 128.0
    # [m] the farthest a tag is heard from, horizontally: each tag's hologram covers only the
    # grid within it of its first scan's reads (its read zone); inf: the whole region
    read_range_m: float = math.inf
    # blocks of the aperture the refined peak's jackknife leaves out one at a time; the region is
    # then at least the box its spread gives at region_level (docs/pipeline.md, "Region"); 0: off
    region_jackknife_blocks: int = 0

    def check(self) -> None:
        """Raise ConfigError, naming the key, if a value is out of range."""
        _choice("sar.combine", self.combine, ("clusters", "channels", "coherent"))
        _positive("sar.max_gap_wavelengths", self.max_gap_wavelengths)
        if self.min_cluster_reads < 1:
            raise ConfigError(f"sar.min_cluster_reads: must be at least 1, got {self.min_cluster_reads}")
        if not self.interval_db < 0:
            raise ConfigError(f"sar.interval_db: must be negative, got {self.interval_db}")
        _choice("sar.interval_scale", self.interval_scale, ("amplitude", "power"))
        if self.refine_factor < 2:
            raise ConfigError(f"sar.refine_factor: must be at least 2, got {self.refine_factor}")
        if not 1 <= self.refine_candidates <= 64:
            raise ConfigError(f"sar.refine_candidates: must be in [1, 64], got {self.refine_candidates}")
        _choice("sar.kernel", self.kernel, ("fast", "reference"))
        _choice("sar.region_box", self.region_box, ("voxels", "lobes"))
        if self.combine == "coherent" and not self.refine:
            raise ConfigError("sar.combine: \"coherent\" needs sar.refine = true (the coherent sum "
                              "is the refinement's)")
        if self.region_box == "lobes" and not self.refine:
            raise ConfigError("sar.region_box: \"lobes\" needs sar.refine = true (the lobes are "
                              "the refinement's)")
        if not 0 <= self.bin_wavelengths <= 0.125:
            raise ConfigError(f"sar.bin_wavelengths: must be in [0, 0.125], got {self.bin_wavelengths}")
        if not self.region_db < 0:
            raise ConfigError(f"sar.region_db: must be negative, got {self.region_db}")
        if not 0 < self.region_level < 1:
            raise ConfigError(f"sar.region_level: must be in (0, 1), got {self.region_level}")
        _positive("sar.region_sigma", self.region_sigma)
        edges, sigmas = tuple(self.region_coherence), tuple(self.region_sigmas)
        if edges or sigmas:
            if len(sigmas) != len(edges) + 1:
                raise ConfigError(f"sar.region_sigmas: needs one value more than sar.region_coherence "
                                  f"({len(edges)} edges), got {len(sigmas)}")
            if list(edges) != sorted(edges) or not all(0 <= e <= 1 for e in edges):
                raise ConfigError("sar.region_coherence: bin edges must ascend within [0, 1]")
            for v in sigmas:
                _positive("sar.region_sigmas", v)
            if not self.refine:
                raise ConfigError("sar.region_coherence: needs sar.refine = true (the coherence is "
                                  "the refined peak's)")
        if len(self.region_axis_factors) != 3:
            raise ConfigError(f"sar.region_axis_factors: three factors [x, y, z], got "
                              f"{len(self.region_axis_factors)}")
        for v in self.region_axis_factors:
            _positive("sar.region_axis_factors", v)
        if len(self.region_margin_m) != 3 or not all(0 <= v <= 5 for v in self.region_margin_m):
            raise ConfigError(f"sar.region_margin_m: three margins [x, y, z] of 0–5 m, got "
                              f"{list(self.region_margin_m)}")
        _positive("sar.max_memory_mb", self.max_memory_mb)
        if not (math.isfinite(self.refine_cache_mb) and self.refine_cache_mb >= 0):
            raise ConfigError(f"sar.refine_cache_mb: a size of 0 MiB or more, got {self.refine_cache_mb}")
        k = self.region_jackknife_blocks
        if isinstance(k, bool) or not isinstance(k, int) or not (k == 0 or 2 <= k <= 64):
            raise ConfigError(f"sar.region_jackknife_blocks: 0 (off) or a whole number of blocks "
                              f"from 2 to 64, got {k!r}")
        if k and not self.refine:
            raise ConfigError("sar.region_jackknife_blocks: needs sar.refine = true (the jackknife "
                              "leaves blocks out of the refinement's sums)")
        if not self.read_range_m > 0:
            raise ConfigError(f"sar.read_range_m: a distance above 0 m (inf: no limit), got "
                              f"{self.read_range_m}")
        if not 0 <= self.floor_reflection <= 0.7:
            raise ConfigError(f"sar.floor_reflection: must be in [0, 0.7], got {self.floor_reflection}")

    @property
    def interval_ratio(self) -> float:
        """Fraction of the peak likelihood that bounds the confidence interval."""
        return self._ratio(self.interval_db)

    @property
    def region_ratio(self) -> float:
        """Fraction of the peak likelihood above which a voxel belongs to the region's box."""
        return self._ratio(self.region_db)

    def _ratio(self, db: float) -> float:
        divisor = 20.0 if self.interval_scale == "amplitude" else 10.0
        return 10.0 ** (db / divisor)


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
            if not 0 <= getattr(self, key) < 1:
                raise ConfigError(f"sim.{key}: must be in [0, 1), got {getattr(self, key)}")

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
