"""How an MKID sorts its photons into measured bins: the confusion and each photon's energy.

An :class:`EnergyBinning` holds the bands (centres, optional widths, or the
:class:`~soapy_pwfs.detectors.energy.SpectralChannels` of a broadband sensor), the
read-out's bin edges and the energy resolution R(lambda); it gives the confusion
matrices of the frame model (P(measured bin | input channel), and per true band) and,
for time-stamped photons, draws each photon's true and measured wavelength and bin.

Wavelengths in nm.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from soapy_pwfs.detectors.band_confusion import (
    FRACTION_ROUND_OFF,
    band_confusion_matrix,
    check_band_edges,
    check_band_wavelengths,
    check_band_widths,
)
from soapy_pwfs.detectors.checks import check_positive_finite
from soapy_pwfs.detectors.energy import (
    FWHM_PER_SIGMA,
    HC_EV_NM,
    ResolutionScaling,
    SpectralChannels,
    band_rows,
    broadband_bin_edges,
    channel_confusion_matrix,
    check_resolving_power,
    check_scaling,
    measure_wavelengths,
    resolving_power_at,
)

__all__ = ["EnergyBinning"]


class EnergyBinning:
    """The energy measurement of an MKID read-out, from input channels to measured bins.

    Parameters
    ----------
    band_wavelengths_nm : sequence of float
        Band centres [nm], strictly ascending, > 0; one measured bin per band.
    resolving_power : float
        R0 = E / dE(FWHM) at ``reference_wavelength_nm`` [dimensionless], > 0; ``inf``
        for perfect energy resolution.
    reference_wavelength_nm : float
        Wavelength at which R = R0 [nm].
    resolution_scaling : {"constant_energy_width", "constant_R", "fano"}
        Wavelength dependence of R, see :func:`~soapy_pwfs.detectors.energy.resolving_power_at`.
    band_edges_nm : sequence of float or None
        ``n_bands + 1`` bin edges [nm], ascending, bracketing each centre. Default:
        midpoints (outer edges 0 and +inf), or with ``channels`` the
        :func:`~soapy_pwfs.detectors.energy.broadband_bin_edges` of the bands' ranges.
    band_widths_nm : sequence of float or None
        Full width of each band's flat true spectrum [nm]; None: monochromatic bands.
    channels : SpectralChannels or None
        The input channels and their true spectra (excludes ``band_widths_nm``);
        None: one channel per band.

    Attributes
    ----------
    confusion_matrix : numpy.ndarray
        ``(n_input_channels, n_bins)``: P(measured bin | input channel).
    band_confusion : numpy.ndarray
        ``(n_bands, n_bins)``: rows = true band (with channels, the photon-weighted
        mean of its channels' rows).
    resolving_power_per_band : numpy.ndarray
        R at each band centre [dimensionless].
    bands_in_own_bins : bool
        Whether every band's (channel's) light lies inside its own bin, so that at
        R = inf a photon's bin is its band with no draw.
    """

    def __init__(
        self,
        band_wavelengths_nm: Sequence[float],
        *,
        resolving_power: float = math.inf,
        reference_wavelength_nm: float = 1000.0,
        resolution_scaling: ResolutionScaling = "constant_energy_width",
        band_edges_nm: Sequence[float] | None = None,
        band_widths_nm: Sequence[float] | None = None,
        channels: SpectralChannels | None = None,
    ) -> None:
        self.band_wavelengths_nm = check_band_wavelengths(band_wavelengths_nm)
        nb = self.band_wavelengths_nm.size
        self.n_bins: int = nb
        self.resolving_power = check_resolving_power(resolving_power)
        self.reference_wavelength_nm = check_positive_finite(
            reference_wavelength_nm, "reference_wavelength_nm"
        )
        check_scaling(resolution_scaling)
        self.resolution_scaling = resolution_scaling
        self.channels = _check_channels(channels, nb, band_widths_nm)
        if self.channels is not None and band_edges_nm is None:
            band_edges_nm = broadband_bin_edges(*self.channels.band_ranges_nm())
        self.band_edges_nm = check_band_edges(band_edges_nm, self.band_wavelengths_nm)
        self.band_widths_nm = check_band_widths(band_widths_nm, self.band_wavelengths_nm)
        self.resolving_power_per_band = resolving_power_at(
            self.band_wavelengths_nm,
            self.resolving_power,
            self.reference_wavelength_nm,
            resolution_scaling,
        )
        if self.channels is not None:
            self._set_channel_confusion()
            return
        self.confusion_matrix: np.ndarray = band_confusion_matrix(
            self.band_wavelengths_nm,
            self.band_edges_nm,
            self.resolving_power,
            self.reference_wavelength_nm,
            resolution_scaling,
            self.band_widths_nm,
        )
        self.band_confusion = self.confusion_matrix
        self.bands_in_own_bins = self.band_widths_nm is None or np.array_equal(
            band_confusion_matrix(
                self.band_wavelengths_nm, self.band_edges_nm, math.inf, 1000.0, "constant_R",
                self.band_widths_nm,
            ),
            np.eye(nb),
        )  # fmt: skip

    def _set_channel_confusion(self) -> None:
        """Per-channel confusion, the band confusion it implies, and whether every
        channel's light lies in its own band's bin (then R = inf needs no binning)."""
        ch = self.channels
        assert ch is not None
        self.confusion_matrix = channel_confusion_matrix(
            ch,
            self.band_edges_nm,
            self.resolving_power,
            self.reference_wavelength_nm,
            self.resolution_scaling,
        )
        self.band_confusion = band_rows(
            ch, self.confusion_matrix, exact=math.isinf(self.resolving_power)
        )
        own = channel_confusion_matrix(ch, self.band_edges_nm)
        self.bands_in_own_bins = bool(
            np.all(own[np.arange(ch.n_channels), ch.band] > 1.0 - FRACTION_ROUND_OFF)
        )

    def measure(
        self, true_band: np.ndarray, rng: np.random.Generator
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """True and measured wavelengths [nm] and bin index (-1 outside all bins) of
        photons of the given input channels."""
        if self.channels is not None:
            return self._measure_channel_wavelength(true_band, rng)
        wl_true = self.band_wavelengths_nm[true_band]
        if math.isinf(self.resolving_power) and self.bands_in_own_bins:
            # Perfect resolution and every band inside its bin: the band is the bin,
            # and the centre stands for the true wavelength (no draw, so the random
            # stream is the same with or without widths).
            return wl_true, wl_true, true_band.astype(np.int64)
        if self.band_widths_nm is None:
            r_true = self.resolving_power_per_band[true_band]
        else:
            # A flat photon spectrum per nm across the band, as band_confusion_matrix.
            wl_true = wl_true + self.band_widths_nm[true_band] * (rng.random(wl_true.size) - 0.5)
            r_true = resolving_power_at(
                wl_true,
                self.resolving_power,
                self.reference_wavelength_nm,
                self.resolution_scaling,
            )
            if math.isinf(self.resolving_power):
                return (wl_true, *self.bin_of(wl_true))
        e_true = HC_EV_NM / wl_true
        sigma = e_true / (r_true * FWHM_PER_SIGMA)
        e_meas = e_true + sigma * rng.standard_normal(true_band.size)
        with np.errstate(divide="ignore"):
            wl_meas = np.where(e_meas > 0.0, HC_EV_NM / np.maximum(e_meas, 0.0), np.inf)
        return (wl_true, *self.bin_of(wl_meas))

    def _measure_channel_wavelength(
        self, channel: np.ndarray, rng: np.random.Generator
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """A true wavelength from the channel's spectrum, a measured one with R."""
        ch = self.channels
        assert ch is not None
        wl_true = ch.draw_true_wavelengths(channel, rng)
        if math.isinf(self.resolving_power) and self.bands_in_own_bins:
            return wl_true, wl_true, ch.band[channel]
        wl_meas = measure_wavelengths(
            wl_true,
            rng,
            self.resolving_power,
            self.reference_wavelength_nm,
            self.resolution_scaling,
        )
        return (wl_true, *self.bin_of(wl_meas))

    def bin_of(self, wl_meas: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``wl_meas`` and its bin index (-1 outside all bins; inf: the reddest)."""
        edges = self.band_edges_nm
        band = np.searchsorted(edges, wl_meas, side="right") - 1
        nb = self.n_bins
        if math.isinf(edges[-1]):
            band = np.where(np.isinf(wl_meas), nb - 1, band)
        band = np.where((band >= 0) & (band < nb), band, -1)
        return wl_meas, band


def _check_channels(
    channels: SpectralChannels | None, n_bands: int, band_widths_nm: Sequence[float] | None
) -> SpectralChannels | None:
    if channels is None:
        return None
    if not isinstance(channels, SpectralChannels):
        raise TypeError(f"channels must be a SpectralChannels (got {type(channels).__name__})")
    if band_widths_nm is not None:
        raise ValueError(
            "give band_widths_nm or channels, not both: channels carry the true spectrum"
        )
    if channels.n_bands != n_bands or np.any(np.bincount(channels.band) == 0):
        raise ValueError(
            f"channels must cover every one of the {n_bands} bands with >= 1 channel "
            f"(got bands {np.unique(channels.band).tolist()})"
        )
    return channels
