"""The ``[sar]`` table: preprocessing, the hologram and the region (thesis §3.2.2–§3.2.4)."""

from __future__ import annotations

import math
from dataclasses import dataclass

from rlsar.config.checks import _choice, _fraction, _positive
from rlsar.errors import ConfigError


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
    region_rival_ratio: float = 0.0  # on a line aperture, P_m's lobes this high are in the region; 0: off
    # on a line aperture, the estimate is the centroid of the peak and those lobes, each weighted
    # by its likelihood over the peak's to this power (docs/pipeline.md, "Region"); 0: the peak
    rival_centroid_power: float = 0.0
    # Γ of a floor the site may have: where the region is within eq. 3.13's bounds, it reaches the
    # peak of the hologram summed with that floor's image in the steering phase too, as the
    # reads cannot tell which floor the room has (docs/pipeline.md, "Region"); 0: off
    region_floor_reflection: float = 0.0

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
        _fraction("sar.region_rival_ratio", self.region_rival_ratio)
        if not 0 <= self.rival_centroid_power <= 64:
            raise ConfigError(f"sar.rival_centroid_power: a power in [0, 64] (0: the peak), got "
                              f"{self.rival_centroid_power}")
        if self.rival_centroid_power and not self.region_rival_ratio:
            raise ConfigError("sar.rival_centroid_power: needs sar.region_rival_ratio (the lobes "
                              "the centroid weighs)")
        if not self.read_range_m > 0:
            raise ConfigError(f"sar.read_range_m: a distance above 0 m (inf: no limit), got "
                              f"{self.read_range_m}")
        if not 0 <= self.floor_reflection <= 0.7:
            raise ConfigError(f"sar.floor_reflection: must be in [0, 0.7], got {self.floor_reflection}")
        if not 0 <= self.region_floor_reflection <= 0.7:
            raise ConfigError(f"sar.region_floor_reflection: must be in [0, 0.7], got "
                              f"{self.region_floor_reflection}")
        if self.region_floor_reflection and not self.refine:
            raise ConfigError("sar.region_floor_reflection: needs sar.refine = true (the floor's "
                              "peak is sought at the refinement's steps)")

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
