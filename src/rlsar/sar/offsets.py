"""Per-channel phase offsets fitted from a session's own reads (``[sar] combine = "coherent"``).

A hopping reader adds an unknown phase θ_c per channel (cable, filters,
synthesiser) on top of each tag's own θ_m, so the channels of one tag cannot
be summed coherently as they come. At a tag's estimate p̂_m, the complex sum
of eq. 3.8 over one channel's reads is Z_mc = S_mc(p̂_m) ≈ |Z_mc| e^{−j(θ_m + θ_c)}:
a model of one offset per tag plus one per channel. The fit finds the unit
rotations u_c = e^{jθ_c} that line up every tag's channels, by alternating
maximisation of Σ_m |Σ_c u_c Z_mc|. Errors of the estimates barely matter: a
position off by Δ shifts channel c's phase by 2 k_c Δr, which differs across the
25 MHz FCC band by under 3 % of itself.

A wrong table is worse than none (a tag's channels then cancel), so the fit
is guarded: a channel enters only when enough tags saw it, and the table is
used only when the tags' channels line up under it (the *alignment*,
|Σ_c u_c Z_mc| / Σ_c |Z_mc|, median over the tags).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np

ChannelKey = tuple[int, int]  # (reader antenna port, channel in kHz)

MIN_TAGS_PER_CHANNEL = 3  # a channel seen by fewer tags gets no offset
MIN_ALIGNMENT = 0.9  # median alignment below which the table is not used
ITERATIONS = 30


@dataclass(frozen=True)
class OffsetTable:
    """Fitted channel rotations u_c = e^{jθ_c} (θ of the first channel is 0) and the fit's quality.

    Attributes:
        rotation: u_c per channel key; a channel missing has no offset.
        alignment: median over the tags of |Σ_c u_c Z_mc| / Σ_c |Z_mc|, in [0, 1].
        tags: tags the fit used.
    """

    rotation: Mapping[ChannelKey, complex]
    alignment: float
    tags: int

    @property
    def usable(self) -> bool:
        """Whether the table may be used: channels fitted and every tag's channels in line."""
        return bool(self.rotation) and self.alignment >= MIN_ALIGNMENT

    def offsets_rad(self) -> dict[ChannelKey, float]:
        """θ_c [rad] in (−π, π] per channel (the compared phase's: doubled for a π-ambiguous reader)."""
        return {k: float(np.angle(u)) for k, u in sorted(self.rotation.items())}


def fit_offsets(phasors: Mapping[str, Mapping[ChannelKey, complex]]) -> OffsetTable:
    """Fit the channel rotations from each tag's per-channel sums Z_mc at its estimate.

    Args:
        phasors: per tag, the complex sum of eq. 3.8 of each channel at the tag's estimate.
    """
    count: dict[ChannelKey, int] = {}
    for per_tag in phasors.values():
        for key in per_tag:
            count[key] = count.get(key, 0) + 1
    channels = sorted(k for k, n in count.items() if n >= MIN_TAGS_PER_CHANNEL)
    col = {k: i for i, k in enumerate(channels)}
    rows = [per_tag for per_tag in phasors.values() if sum(k in col for k in per_tag) >= 2]
    if not channels or len(rows) < MIN_TAGS_PER_CHANNEL:
        return OffsetTable({}, 0.0, 0)
    z = np.zeros((len(rows), len(channels)), dtype=np.complex128)
    for m, per_tag in enumerate(rows):
        for key, value in per_tag.items():
            if key in col:
                z[m, col[key]] = value
    # start from the best-read tag's own phases, then alternate tag and channel rotations
    start = z[int(np.argmax(np.abs(z).sum(axis=1)))]
    u = np.where(np.abs(start) > 0, np.conj(_unit(start)), 1.0)
    for _ in range(ITERATIONS):
        v = _unit(z @ u)  # each tag's common phase
        u = np.conj(_unit(np.conj(v) @ z))
        u = np.where(np.abs(u) > 0, u, 1.0)
    u = u * np.conj(u[0])
    alignment = np.abs(z @ u) / np.maximum(np.abs(z).sum(axis=1), 1e-300)
    return OffsetTable({k: complex(u[i]) for k, i in col.items()}, float(np.median(alignment)),
                       len(rows))


def _unit(z: np.ndarray) -> np.ndarray:
    mag = np.abs(z)
    return np.where(mag > 0, z / np.where(mag > 0, mag, 1.0), 0.0)


def given_offsets(channels_khz: Sequence[float], offsets_rad: Sequence[float], phase_multiple: int,
                  ports: Iterable[int]) -> OffsetTable:
    """A calibrated rig's table (``[reader] channel_offsets_rad``), for the compared phase.

    θ_c is the reader's offset on channel c; the compared phase carries
    ``phase_multiple`` times it (2 for the doubled phase of a π-ambiguous
    reader in channel mode). The same table holds for every antenna port.
    """
    rotation = {(port, int(round(khz))): complex(np.exp(1j * phase_multiple * theta))
                for port in ports for khz, theta in zip(channels_khz, offsets_rad, strict=True)}
    return OffsetTable(rotation, 1.0, 0)
