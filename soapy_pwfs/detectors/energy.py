"""Energy resolution of an MKID: R(lambda), measured wavelengths and band confusion.

An MKID measures each photon's energy with a Gaussian error of FWHM ``E / R(lambda)``
(:func:`resolving_power_at` states the model of R against wavelength) and the read-out
assigns the photon to the bin (band) whose wavelength range holds ``hc / E_measured``.
What lands in each bin therefore depends on the true spectrum of the light, not only
on the band centres: :class:`SpectralChannels` describes it (one channel per
wavelength sample of each band, its photons spread over piecewise-flat cells of its
sub-interval), :func:`channel_confusion_matrix` gives P(measured bin | channel) and
:func:`band_confusion` the band-confusion matrix (rows = true band).

Wavelengths in nm, energies in eV.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
from scipy.special import ndtr

from soapy_pwfs.detectors.checks import check_positive_finite

__all__ = [
    "HC_EV_NM",
    "ResolutionScaling",
    "SpectralChannels",
    "band_confusion",
    "band_rows",
    "broadband_bin_edges",
    "channel_confusion_matrix",
    "measure_wavelengths",
    "resolving_power_at",
]

#: Planck constant times speed of light, in eV nm (CODATA 2018, exact).
HC_EV_NM = 1239.8419843320026

#: FWHM / sigma for a Gaussian.
FWHM_PER_SIGMA = 2.0 * math.sqrt(2.0 * math.log(2.0))

ResolutionScaling = Literal["constant_energy_width", "constant_R", "fano"]
_SCALING_EXPONENT: dict[str, float] = {
    "constant_energy_width": 1.0,
    "constant_R": 0.0,
    "fano": 0.5,
}


def check_resolving_power(resolving_power: float) -> float:
    r0 = float(resolving_power)
    if math.isnan(r0) or r0 <= 0.0:
        raise ValueError(
            f"resolving_power must be > 0 (got {r0!r}); use inf for perfect energy resolution"
        )
    return r0


def check_scaling(resolution_scaling: str) -> float:
    try:
        return _SCALING_EXPONENT[resolution_scaling]
    except KeyError:
        raise ValueError(
            f"resolution_scaling must be one of {sorted(_SCALING_EXPONENT)} "
            f"(got {resolution_scaling!r})"
        ) from None


def resolving_power_at(
    wavelength_nm: float | np.ndarray,
    resolving_power: float,
    reference_wavelength_nm: float = 1000.0,
    resolution_scaling: ResolutionScaling = "constant_energy_width",
) -> np.ndarray:
    """Energy resolving power R = E / dE(FWHM) at the given wavelengths.

    Parameters
    ----------
    wavelength_nm : float or numpy.ndarray
        Wavelengths [nm], > 0.
    resolving_power : float
        R0, the resolving power at ``reference_wavelength_nm`` [dimensionless], > 0;
        ``inf`` for perfect energy resolution.
    reference_wavelength_nm : float
        Wavelength at which R = R0 [nm].
    resolution_scaling : {"constant_energy_width", "constant_R", "fano"}
        ``constant_energy_width``: R = R0 lambda_ref / lambda (the FWHM in energy is
        the same at every wavelength, the Mazin-lab convention);
        ``constant_R``: R = R0;
        ``fano``: R = R0 (lambda_ref / lambda)**0.5 (Fano-limited, R ~ sqrt(E)).

    Returns
    -------
    numpy.ndarray
        R at each wavelength [dimensionless], same shape as ``wavelength_nm``.
    """
    r0 = check_resolving_power(resolving_power)
    lam_ref = check_positive_finite(reference_wavelength_nm, "reference_wavelength_nm")
    exponent = check_scaling(resolution_scaling)
    lam = np.asarray(wavelength_nm, dtype=np.float64)
    if np.any(~(lam > 0.0)):
        raise ValueError(f"wavelength_nm must be > 0 nm (got {lam.tolist()})")
    return r0 * (lam_ref / lam) ** exponent


def bin_probabilities(
    lam_true_nm: np.ndarray,
    edges: np.ndarray,
    resolving_power: float,
    reference_wavelength_nm: float,
    resolution_scaling: ResolutionScaling,
) -> np.ndarray:
    """P(measured in bin j | true wavelength), ``(n_wavelengths, n_bins)``."""
    r = resolving_power_at(
        lam_true_nm, resolving_power, reference_wavelength_nm, resolution_scaling
    )
    with np.errstate(divide="ignore"):
        e_edges = HC_EV_NM / edges  # descending; lambda = 0 -> +inf energy
    if math.isinf(edges[-1]):
        # The reddest bin takes every measured energy below its upper edge,
        # including the unphysical E <= 0 tail of the Gaussian, so rows sum to 1.
        e_edges[-1] = -np.inf
    e_true = HC_EV_NM / lam_true_nm
    sigma = e_true / (r * FWHM_PER_SIGMA)
    cdf = ndtr((e_edges[None, :] - e_true[:, None]) / sigma[:, None])
    # Bin j spans energies (e_edges[j+1], e_edges[j]].
    return cdf[:, :-1] - cdf[:, 1:]


def broadband_bin_edges(lower_nm: Sequence[float], upper_nm: Sequence[float]) -> np.ndarray:
    """Measured-bin edges of bands given by their ranges: the bins are the bands.

    Between two bands the edge is the middle of the gap between them, so for
    contiguous bands it is their common edge (a photon is assigned to the band its
    measured wavelength falls in); the outer bins are open-ended (0 and +inf), so
    every photon is kept.

    Parameters
    ----------
    lower_nm, upper_nm : sequence of float
        Band edges [nm], bands ascending and not overlapping.

    Returns
    -------
    numpy.ndarray
        ``(n_bands + 1,)`` edges [nm].
    """
    lo = np.asarray(lower_nm, dtype=np.float64)
    hi = np.asarray(upper_nm, dtype=np.float64)
    if lo.ndim != 1 or lo.size == 0 or hi.shape != lo.shape or np.any(hi <= lo):
        raise ValueError("lower_nm and upper_nm must be 1-D, equal length, lower < upper")
    if np.any(lo[1:] < hi[:-1] * (1.0 - 1e-12)):
        raise ValueError(f"bands must not overlap (lower {lo.tolist()}, upper {hi.tolist()} nm)")
    mid = 0.5 * (hi[:-1] + lo[1:])
    return np.concatenate(([0.0], mid, [np.inf]))


@dataclass(frozen=True)
class SpectralChannels:
    """The true light of each input channel of an energy-resolving detector.

    A channel is one wavelength sample of one band: its photons have true wavelengths
    spread over its sub-interval, as piecewise-flat cells (the source spectrum).

    Attributes
    ----------
    band : numpy.ndarray
        ``(n_channels,)`` band of each channel (its QE, and the row of the band
        confusion it adds to).
    cell_edges_nm : tuple of numpy.ndarray
        Per channel, ascending cell edges [nm] (its sub-interval).
    cell_weights : tuple of numpy.ndarray
        Per channel, photon fraction of each cell, summing to 1.
    weights : numpy.ndarray
        ``(n_channels,)`` share of its band's photons in each channel (normalised here
        to sum 1 per band).
    """

    band: np.ndarray
    cell_edges_nm: tuple[np.ndarray, ...]
    cell_weights: tuple[np.ndarray, ...]
    weights: np.ndarray

    def __post_init__(self) -> None:
        band = np.asarray(self.band, dtype=np.int64)
        n = band.size
        if band.ndim != 1 or n == 0 or np.any(band < 0) or np.any(np.diff(band) < 0):
            raise ValueError("band must list a band index >= 0 per channel, ascending")
        if len(self.cell_edges_nm) != n or len(self.cell_weights) != n:
            raise ValueError(f"cell_edges_nm and cell_weights need one entry per channel ({n})")
        edges, cells = [], []
        for c, (e, w) in enumerate(zip(self.cell_edges_nm, self.cell_weights, strict=True)):
            e = np.asarray(e, dtype=np.float64)
            w = np.asarray(w, dtype=np.float64)
            if e.ndim != 1 or e.size < 2 or w.shape != (e.size - 1,):
                raise ValueError(f"channel {c}: needs M + 1 cell edges and M cell weights")
            if not (np.all(np.isfinite(e)) and e[0] > 0 and np.all(np.diff(e) > 0)):
                raise ValueError(f"channel {c}: cell edges must be finite, > 0, ascending")
            if not (np.all(np.isfinite(w)) and np.all(w >= 0) and w.sum() > 0):
                raise ValueError(f"channel {c}: cell weights must be finite, >= 0, not all 0")
            edges.append(e)
            cells.append(w / w.sum())
        share = np.asarray(self.weights, dtype=np.float64)
        if share.shape != (n,) or not np.all(np.isfinite(share)) or np.any(share < 0):
            raise ValueError(f"weights must be {n} finite values >= 0")
        totals = np.bincount(band, weights=share)
        if np.any(totals[band] <= 0):
            raise ValueError("weights: every band needs a channel with light")
        share = share / totals[band]
        object.__setattr__(self, "band", band)
        object.__setattr__(self, "cell_edges_nm", tuple(edges))
        object.__setattr__(self, "cell_weights", tuple(cells))
        object.__setattr__(self, "weights", share)

    @classmethod
    def flat(
        cls,
        lower_nm: Sequence[float],
        upper_nm: Sequence[float],
        band: Sequence[int],
        weights: Sequence[float] | None = None,
    ) -> SpectralChannels:
        """Channels whose photons are spread flat per nm over ``[lower, upper]``."""
        lo = np.asarray(lower_nm, dtype=np.float64)
        hi = np.asarray(upper_nm, dtype=np.float64)
        b = np.asarray(band, dtype=np.int64)
        if weights is None:
            counts = np.bincount(b)
            weights = 1.0 / counts[b]
        return cls(
            b,
            tuple(np.array([a, z]) for a, z in zip(lo, hi, strict=True)),
            tuple(np.ones(1) for _ in lo),
            np.asarray(weights, dtype=np.float64),
        )

    @property
    def n_channels(self) -> int:
        """Number of channels."""
        return int(self.band.size)

    @property
    def n_bands(self) -> int:
        """Number of bands (highest band index + 1)."""
        return int(self.band.max()) + 1

    @property
    def lower_nm(self) -> np.ndarray:
        """``(n_channels,)`` lower end of each channel's light [nm]."""
        return np.array([e[0] for e in self.cell_edges_nm])

    @property
    def upper_nm(self) -> np.ndarray:
        """``(n_channels,)`` upper end of each channel's light [nm]."""
        return np.array([e[-1] for e in self.cell_edges_nm])

    def band_ranges_nm(self) -> tuple[np.ndarray, np.ndarray]:
        """``(lower, upper)`` of each band: the extent of its channels [nm]."""
        lo = np.full(self.n_bands, np.inf)
        hi = np.zeros(self.n_bands)
        np.minimum.at(lo, self.band, self.lower_nm)
        np.maximum.at(hi, self.band, self.upper_nm)
        return lo, hi

    def draw_true_wavelengths(self, channel: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """True wavelengths [nm] of photons of the given channels (their spectrum)."""
        channel = np.asarray(channel, dtype=np.int64)
        lo_cells = np.concatenate([e[:-1] for e in self.cell_edges_nm])
        hi_cells = np.concatenate([e[1:] for e in self.cell_edges_nm])
        if lo_cells.size == self.n_channels:
            cell = channel
        else:
            # Channel c's cumulative cell weights shifted by c: one search for all.
            first = np.concatenate(([0], np.cumsum([w.size for w in self.cell_weights])))
            cumulative = np.concatenate([c + np.cumsum(w) for c, w in enumerate(self.cell_weights)])
            u = channel + rng.random(channel.size) * (1.0 - 1e-12)
            cell = np.searchsorted(cumulative, u, side="right")
            cell = np.clip(cell, first[channel], first[channel + 1] - 1)
        lo, hi = lo_cells[cell], hi_cells[cell]
        return lo + (hi - lo) * rng.random(channel.size)


#: Gauss-Legendre nodes per panel of the in-channel wavelength integral.
_NODES_PER_PANEL = 8
#: Panels per energy-resolution sigma (in wavelength) across a cell, and the cap.
_PANELS_PER_SIGMA = 2.0
_MAX_PANELS = 4096


def _channel_nodes(
    edges: np.ndarray,
    cells: np.ndarray,
    resolving_power: float,
    reference_wavelength_nm: float,
    resolution_scaling: ResolutionScaling,
) -> tuple[np.ndarray, np.ndarray]:
    """True-wavelength quadrature nodes [nm] and weights (sum 1) of one channel.

    Composite Gauss-Legendre per cell, panels no wider than half the cell's narrowest
    wavelength sigma of the energy response (the bin-edge step of the probability has
    that width).
    """
    r = resolving_power_at(edges, resolving_power, reference_wavelength_nm, resolution_scaling)
    sigma = edges / (r * FWHM_PER_SIGMA)
    x, w = np.polynomial.legendre.leggauss(_NODES_PER_PANEL)
    nodes, weights = [], []
    for m in range(cells.size):
        a, b = edges[m], edges[m + 1]
        if cells[m] == 0.0:
            continue
        s_min = min(sigma[m], sigma[m + 1])
        n_panels = int(np.clip(np.ceil(_PANELS_PER_SIGMA * (b - a) / s_min), 1, _MAX_PANELS))
        t = (np.arange(n_panels)[:, None] + 0.5 * (x[None, :] + 1.0)).ravel() / n_panels
        nodes.append(a + (b - a) * t)
        weights.append(cells[m] * np.tile(w, n_panels) / (2.0 * n_panels))
    return np.concatenate(nodes), np.concatenate(weights)


def channel_confusion_matrix(
    channels: SpectralChannels,
    band_edges_nm: Sequence[float],
    resolving_power: float = math.inf,
    reference_wavelength_nm: float = 1000.0,
    resolution_scaling: ResolutionScaling = "constant_energy_width",
) -> np.ndarray:
    """P(measured in bin j | a photon of channel c), ``(n_channels, n_bins)``.

    Parameters
    ----------
    channels : SpectralChannels
        The true light of every channel.
    band_edges_nm : sequence of float
        ``n_bins + 1`` ascending bin edges [nm] (:func:`broadband_bin_edges`). Photons
        measured outside finite outer edges are lost, so rows then sum to less than 1.
    resolving_power : float
        R0 at ``reference_wavelength_nm`` [dimensionless]; ``inf``: the fraction of
        each channel's light inside each bin.
    reference_wavelength_nm : float
        Wavelength at which R = R0 [nm].
    resolution_scaling : {"constant_energy_width", "constant_R", "fano"}
        Wavelength dependence of R (:func:`resolving_power_at`).
    """
    edges = np.asarray(band_edges_nm, dtype=np.float64)
    if edges.ndim != 1 or edges.size < 2 or edges[0] < 0 or np.any(np.diff(edges) <= 0):
        raise ValueError("band_edges_nm must be >= 0 nm and strictly ascending")
    n_bins = edges.size - 1
    out = np.zeros((channels.n_channels, n_bins))
    if math.isinf(check_resolving_power(resolving_power)):
        for c, (e, w) in enumerate(zip(channels.cell_edges_nm, channels.cell_weights, strict=True)):
            overlap = np.minimum(e[1:, None], edges[None, 1:]) - np.maximum(
                e[:-1, None], edges[None, :-1]
            )
            fraction = np.clip(overlap, 0.0, None) / np.diff(e)[:, None]
            out[c] = w @ fraction
        out[out < 1e-12] = 0.0
        return out
    for c, (e, w) in enumerate(zip(channels.cell_edges_nm, channels.cell_weights, strict=True)):
        lam, weight = _channel_nodes(
            e, w, resolving_power, reference_wavelength_nm, resolution_scaling
        )
        p = bin_probabilities(
            lam, edges, resolving_power, reference_wavelength_nm, resolution_scaling
        )
        out[c] = weight @ p
    return out


def band_confusion(
    channels: SpectralChannels,
    band_edges_nm: Sequence[float],
    resolving_power: float = math.inf,
    reference_wavelength_nm: float = 1000.0,
    resolution_scaling: ResolutionScaling = "constant_energy_width",
) -> np.ndarray:
    """The band-confusion matrix: P(measured in bin j | a photon of true band i).

    Row ``i`` is the photon-weighted mean of the rows of band ``i``'s channels
    (``channels.weights``: the source spectrum across the band), so it follows the
    actual spectrum and R, not only the band centres. Rows sum to 1 minus the photons
    measured outside every bin.

    Returns
    -------
    numpy.ndarray
        ``(n_bands, n_bins)``.
    """
    per_channel = channel_confusion_matrix(
        channels, band_edges_nm, resolving_power, reference_wavelength_nm, resolution_scaling
    )
    return band_rows(channels, per_channel, exact=math.isinf(float(resolving_power)))


def band_rows(channels: SpectralChannels, per_channel: np.ndarray, exact: bool) -> np.ndarray:
    """Band-confusion rows from channel rows: each band's photon-weighted mean.

    ``exact`` (perfect resolution): shares that are 0 or 1 up to the round-off of the
    weights are set to 0 or 1, so bands inside their bins give the identity exactly.
    """
    out = np.zeros((channels.n_bands, per_channel.shape[1]))
    np.add.at(out, channels.band, channels.weights[:, None] * per_channel)
    if exact:
        out[np.abs(out - 1.0) < 1e-12] = 1.0
        out[out < 1e-12] = 0.0
    return out


def measure_wavelengths(
    true_nm: np.ndarray,
    rng: np.random.Generator,
    resolving_power: float,
    reference_wavelength_nm: float = 1000.0,
    resolution_scaling: ResolutionScaling = "constant_energy_width",
) -> np.ndarray:
    """Measured wavelengths [nm] of photons of true wavelengths ``true_nm``.

    The energy error is Gaussian with FWHM ``E / R(lambda_true)``; a measured energy
    <= 0 (the far tail at very low R) reads as ``inf``. ``R = inf`` returns the true
    wavelengths and draws nothing.
    """
    true_nm = np.asarray(true_nm, dtype=np.float64)
    if math.isinf(check_resolving_power(resolving_power)):
        return true_nm.copy()
    r = resolving_power_at(true_nm, resolving_power, reference_wavelength_nm, resolution_scaling)
    e_true = HC_EV_NM / true_nm
    e_meas = e_true + e_true / (r * FWHM_PER_SIGMA) * rng.standard_normal(true_nm.size)
    with np.errstate(divide="ignore"):
        return np.where(e_meas > 0.0, HC_EV_NM / np.maximum(e_meas, 0.0), np.inf)
