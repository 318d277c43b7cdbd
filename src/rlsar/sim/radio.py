"""Radio model of the simulated reader: backscatter link budget, phase, readability.

Everything is vectorised over reads. The link is monostatic (one antenna
sends and receives), so every one-way loss counts twice (Friis applied
forward and back, e.g. Nikitin & Rao's backscatter link budget):

    RSSI = P_tx + 2 G_reader(θ) + 2 G_tag − 2 L_pol − 2 L_cable − L_bs
           + 40 log10(λ / (4π r)) − 2 L_nlos + multipath + noise

The reported phase follows the convention of docs/formats.md: it grows with the one-way distance r,
φ = (4π r/λ + θ_tag + θ_channel − arg(multipath) + noise) mod P.
The readability t_r of thesis eq. 4.1 turns the RSSI into a read probability.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from rlsar.config import SimConfig

RSSI_ALWAYS_READ_DBM = -48.0  # [dBm] above this every read succeeds (thesis eq. 4.1)
RSSI_NEVER_READ_DBM = -80.0  # [dBm] below this none does (thesis eq. 4.1)
FCC_CHANNELS_HZ = 902.75e6 + 0.5e6 * np.arange(50)  # [Hz] FCC part 15.247 hop set
COUPLING_BLOCK = 65_536  # reads whose neighbours' paths are summed at once (a few MB each)


def readability(rssi_dbm: np.ndarray) -> np.ndarray:
    """Read probability t_r of thesis eq. 4.1: linear from 0 at −80 dBm to 1 at −48 dBm."""
    span = RSSI_ALWAYS_READ_DBM - RSSI_NEVER_READ_DBM
    return np.clip(1.0 - (RSSI_ALWAYS_READ_DBM - rssi_dbm) / span, 0.0, 1.0)


def pattern_exponent(beamwidth_deg: float) -> float:
    """Exponent q of a cos^q power pattern with the given half-power beamwidth."""
    return math.log(0.5) / math.log(math.cos(math.radians(beamwidth_deg) / 2))


@dataclass(frozen=True)
class Surface:
    """A reflecting rectangle on a vertical plane ``axis`` = ``at`` (axis 0 is x, 1 is y).

    ``span_a`` and ``span_z`` bound the rectangle along the other horizontal axis
    and in height [m].
    """

    axis: int
    at: float
    span_a: tuple[float, float]
    span_z: tuple[float, float]


class RadioModel:
    """Link budget, multipath and phase of the simulated reader (thesis §4.2)."""

    def __init__(self, sim: SimConfig, surfaces: tuple[Surface, ...] = ()) -> None:
        self.sim = sim
        self.q = pattern_exponent(sim.beamwidth_deg)
        self.surfaces = surfaces if sim.multipath else ()
        self.constant_db = (
            sim.tx_power_dbm + 2 * sim.reader_gain_dbi + 2 * sim.tag_gain_dbi
            - 2 * sim.polarization_loss_db - 2 * sim.cable_loss_db - sim.backscatter_loss_db
        )

    def pattern_db(self, cos_down: np.ndarray) -> np.ndarray:
        """Reader antenna gain relative to boresight (straight down) [dB], one way."""
        c = np.clip(cos_down, 1e-6, 1.0)
        return np.maximum(10.0 * self.q * np.log10(c), self.sim.sidelobe_db)

    def direct_rssi_dbm(
        self, r_m: np.ndarray, cos_down: np.ndarray, los: np.ndarray, wavelength_m: np.ndarray
    ) -> np.ndarray:
        """Noise-free RSSI of the direct path [dBm] (no multipath)."""
        path = 40.0 * np.log10(wavelength_m / (4.0 * math.pi * r_m))
        return (self.constant_db + 2.0 * self.pattern_db(cos_down) + path
                - 2.0 * self.sim.nlos_loss_db * (~los))

    def multipath(
        self, antenna: np.ndarray, tag: np.ndarray, r0: np.ndarray, wavenumber: np.ndarray
    ) -> np.ndarray:
        """Round-trip channel relative to the direct path, complex, shape (n,).

        Image method: one bounce off the floor (z = 0) and off each furniture
        surface whose specular point lies on it. The one-way channel is
        h = 1 + Σ Γ_p (g_p/g_0)(r_0/r_p) e^{-jk(r_p − r_0)}; the backscatter
        round trip is h².

        Args:
            antenna: antenna positions, shape (n, 3) [m].
            tag: tag positions, shape (n, 3) [m].
            r0: direct distances, shape (n,) [m].
            wavenumber: 2π/λ per read [rad/m].
        """
        h = np.ones(r0.shape[0], dtype=np.complex128)
        if not self.sim.multipath:
            return h
        g0 = self._amplitude(antenna[:, 2] - tag[:, 2], r0)
        image = tag * np.array([1.0, 1.0, -1.0])
        h += self._bounce(antenna, image, r0, g0, wavenumber, self.sim.floor_reflection)
        for s in self.surfaces:
            other = 1 - s.axis
            a_side = antenna[:, s.axis] - s.at
            t_side = tag[:, s.axis] - s.at
            # the image of the tag in the plane; the specular point is where the
            # antenna-to-image line crosses it, at fraction u = a/(a + t) of the way
            same_side = a_side * t_side > 0
            u = a_side / np.where(same_side, a_side + t_side, 1.0)
            pa = antenna[:, other] + u * (tag[:, other] - antenna[:, other])
            pz = antenna[:, 2] + u * (tag[:, 2] - antenna[:, 2])
            hit = (same_side & (pa >= s.span_a[0]) & (pa <= s.span_a[1])
                   & (pz >= s.span_z[0]) & (pz <= s.span_z[1]))
            if not hit.any():
                continue
            image = tag.copy()
            image[:, s.axis] = 2.0 * s.at - tag[:, s.axis]
            idx = np.flatnonzero(hit)
            if idx.size:
                h[idx] += self._bounce(antenna[idx], image[idx], r0[idx], g0[idx], wavenumber[idx],
                                       self.sim.surface_reflection)
        return h * h

    def coupling(self, antenna: np.ndarray, tag: np.ndarray, neighbours: np.ndarray,
                 r0: np.ndarray, wavenumber: np.ndarray) -> np.ndarray:
        """One-way channel added by nearby tags that re-radiate onto the read one, complex (n,).

        Each neighbour n (rows of ``neighbours``, shape (n, K, 3), NaN where a read's
        tag has fewer) is a scatterer on the path antenna → n → tag, of amplitude
        ``tag_coupling`` · (λ/4)/d at distance d from the tag (a dipole's near
        field falls off about so), times r0 over the longer path:
        Σ_n Γ_c (λ/4d)(r_0/(r_an + d)) e^{-jk(r_an + d − r_0)}.
        """
        gamma = self.sim.tag_coupling
        out = np.zeros(r0.shape[0], dtype=np.complex128)
        if not gamma or neighbours.shape[1] == 0:
            return out
        for a in range(0, r0.shape[0], COUPLING_BLOCK):  # reads × neighbours at a time, bounded
            b = slice(a, a + COUPLING_BLOCK)
            to_antenna = np.linalg.norm(antenna[b, None, :] - neighbours[b], axis=2)
            to_tag = np.linalg.norm(tag[b, None, :] - neighbours[b], axis=2)
            k, r = wavenumber[b, None], r0[b, None]
            term = (gamma * (0.5 * math.pi / k) / to_tag * (r / (to_antenna + to_tag))
                    * np.exp(-1j * k * (to_antenna + to_tag - r)))
            out[b] = np.nansum(term, axis=1)
        return out

    def _amplitude(self, dz: np.ndarray, r: np.ndarray) -> np.ndarray:
        return 10.0 ** (self.pattern_db(dz / r) / 20.0)

    def _bounce(self, antenna, image, r0, g0, k, gamma):
        d = antenna - image
        rp = np.sqrt(np.einsum("ij,ij->i", d, d))
        gp = self._amplitude(antenna[:, 2] - image[:, 2], rp)
        return gamma * (gp / g0) * (r0 / rp) * np.exp(-1j * k * (rp - r0))
