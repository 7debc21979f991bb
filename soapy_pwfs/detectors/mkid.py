"""MKID (microwave kinetic inductance detector) array model.

An MKID pixel counts individual photons and measures the energy of each one with a
limited resolving power R = E / dE, so a polychromatic image is split into spectral
bands by the detector itself, with some leakage between neighbouring bands. There
is no read noise; the dominant non-idealities are the energy resolution, the dead
time after each detected photon, dead (unresonated) pixels, hot pixels and dark
counts.

Three models are offered:

* a frame model (:meth:`MKIDDetector.expected_counts`, :meth:`MKIDDetector.detect`)
  that works on mean photon numbers per frame and is what the AO loop uses;
* a photon-list model (:meth:`MKIDDetector.photon_list`,
  :mod:`~soapy_pwfs.detectors.photon_list`) that draws every photon with an arrival
  time and a measured wavelength, and applies the dead time exactly;
* a time-resolved stream (:class:`~soapy_pwfs.detectors.photon_stream.PhotonStream`)
  that does the same for successive time slices of any length, carrying each
  pixel's dead time across slices, with arrival times quantised to the read-out
  sample period and memory bounded by cutting bright slices into chunks.

The detector's input is one image per *channel*: a band (its light at the band
centre, the default) or, with :class:`~soapy_pwfs.detectors.energy.SpectralChannels`,
each wavelength sample of each band, whose photons have true wavelengths spread over
the sample's sub-interval; its output is one image per measured bin (band). How
photons are sorted into bins (the confusion matrices, each photon's measured
energy) is the detector's
:class:`~soapy_pwfs.detectors.energy_binning.EnergyBinning`.

Wavelengths are in nm, times in s (dead time in us at the constructor), rates in
counts per second per pixel, counts in photons (detected events) per pixel per frame.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from soapy_pwfs.detectors.band_confusion import check_band_wavelengths
from soapy_pwfs.detectors.checks import (
    check_non_negative_finite,
    check_photons,
    check_positive_finite,
    check_rng,
    check_shape,
)
from soapy_pwfs.detectors.count_rate import CountRateLimit, CountRateModel
from soapy_pwfs.detectors.dead_time import (
    bin_variance_factor,
    dead_time_fano,
)
from soapy_pwfs.detectors.energy import ResolutionScaling, SpectralChannels
from soapy_pwfs.detectors.energy_binning import EnergyBinning
from soapy_pwfs.detectors.mkid_events import MeanEvents, bin_anticorrelation, round_stochastically
from soapy_pwfs.detectors.mkid_modulated import ModulatedCounting
from soapy_pwfs.detectors.mkid_photons import DatedPhotons
from soapy_pwfs.detectors.pixel_defects import PixelDefects

__all__ = ["MKIDDetector"]


class MKIDDetector(ModulatedCounting, DatedPhotons):
    """Photon-counting, energy-resolving MKID array.

    Parameters
    ----------
    shape : tuple of int
        ``(ny, nx)`` pixels.
    band_wavelengths_nm : sequence of float
        Centre wavelengths of the simulated bands [nm], strictly ascending, > 0.
        The detector outputs one measured band per input band.
    frame_time_s : float
        Integration time of one frame [s], > 0.
    resolving_power : float
        R0 = E / dE(FWHM) at ``reference_wavelength_nm`` [dimensionless], > 0;
        ``inf`` (default) for perfect band separation.
    reference_wavelength_nm : float
        Wavelength at which R = R0 [nm].
    resolution_scaling : {"constant_energy_width", "constant_R", "fano"}
        Wavelength dependence of R, see
        :func:`~soapy_pwfs.detectors.energy.resolving_power_at`.
    band_edges_nm : sequence of float or None
        ``n_bands + 1`` measured-bin edges [nm], ascending, bracketing each centre.
        Default: midpoints, outer edges 0 and +inf.
    band_widths_nm : sequence of float or None
        Full width of each band's true spectrum [nm] (flat per nm), one per band;
        photons near a bin edge are then misassigned, see
        :func:`~soapy_pwfs.detectors.band_confusion.band_confusion_matrix`. ``None``:
        monochromatic bands at their centres.
    channels : SpectralChannels or None
        The input channels (wavelength samples of the bands) and their true spectra:
        the input photons are then ``(channel, y, x)``, each photon gets a true
        wavelength drawn from its channel's cells and a measured one with R, and the
        confusion is per channel (:func:`~soapy_pwfs.detectors.energy.channel_confusion_matrix`).
        Default bin edges: :func:`~soapy_pwfs.detectors.energy.broadband_bin_edges`
        of the bands' ranges. Excludes ``band_widths_nm``. None: one channel per band.
    dead_time_us : float
        Non-paralyzable dead time after each detected photon [us], >= 0; default 0
        (the ideal counter, as ``detector.dead_time_us``; measured arrays: ~10).
    pixel_yield : float
        Probability that a pixel works, in (0, 1].
    quantum_efficiency : float or sequence of float
        Detection probability per band (scalar or one per band), in [0, 1].
    hot_pixel_fraction : float
        Probability that a working pixel is hot, in [0, 1].
    hot_pixel_rate_hz : float
        Extra false-count rate on a hot pixel [counts / s], spread equally over bands.
    dark_count_rate_hz : float
        False-count rate on every working pixel [counts / s], spread equally over bands.
    rng : numpy.random.Generator or None
        Draws the static dead and hot pixel maps at construction
        (default ``numpy.random.default_rng(0)``, so maps are reproducible).
    max_count_rate_hz : float
        Per-pixel count-rate limit of the readout [counts / s], > 0; ``inf`` (default):
        none. What happens above it is ``count_rate_model``
        (:mod:`~soapy_pwfs.detectors.count_rate`).
    count_rate_model : {"cap", "non_paralyzable"}
        ``cap``: at most ``floor(max_count_rate_hz * frame_time_s)`` events kept per
        pixel per frame; ``non_paralyzable``: a readout busy ``1 / max_count_rate_hz``
        after each event.

    Attributes
    ----------
    energy_binning : EnergyBinning
        How the photons are sorted into measured bins (the confusion matrices, each
        photon's measured energy).
    pixel_defects : PixelDefects
        Dead and hot pixels and the false-count rates.
    alive_mask : numpy.ndarray
        ``(ny, nx)`` bool, False for dead pixels.
    hot_mask : numpy.ndarray
        ``(ny, nx)`` bool, True for hot pixels (always alive).
    confusion_matrix : numpy.ndarray
        ``(n_input_channels, n_measured_band)``: P(measured bin | input channel).
    band_confusion : numpy.ndarray
        ``(n_true_band, n_measured_band)``: rows = true band (with channels, the
        photon-weighted mean of its channels' rows).
    n_input_channels : int
        Channels of the input photons (the bands, or all samples).
    resolving_power_per_band : numpy.ndarray
        R at each band centre [dimensionless].
    band_edges_nm : numpy.ndarray
        Measured-bin edges [nm].
    n_output_bands : int
        Number of bands in the detected cube (= number of input bands).

    Notes
    -----
    In the frame model the dead time is a mean rate loss, m = n / (1 + n tau), with n
    the total rate of registered photons in the pixel (every photon that reaches the
    pixel and passes the QE makes it blind, whichever bin its measured energy falls
    in). Dark and hot-pixel counts are added after the loss and do not cause dead
    time. :meth:`detect` draws Poisson counts around these means, which is exact
    for the band reassignment (Poisson splitting) but ignores the sub-Poisson
    variance that dead time gives real counts; :meth:`photon_list` is exact.
    """

    def __init__(
        self,
        shape: tuple[int, int],
        band_wavelengths_nm: Sequence[float],
        frame_time_s: float,
        *,
        resolving_power: float = math.inf,
        reference_wavelength_nm: float = 1000.0,
        resolution_scaling: ResolutionScaling = "constant_energy_width",
        band_edges_nm: Sequence[float] | None = None,
        band_widths_nm: Sequence[float] | None = None,
        channels: SpectralChannels | None = None,
        dead_time_us: float = 0.0,
        pixel_yield: float = 1.0,
        quantum_efficiency: float | Sequence[float] = 1.0,
        hot_pixel_fraction: float = 0.0,
        hot_pixel_rate_hz: float = 1e4,
        dark_count_rate_hz: float = 0.0,
        rng: np.random.Generator | None = None,
        max_count_rate_hz: float = math.inf,
        count_rate_model: CountRateModel = "cap",
    ) -> None:
        self.shape = check_shape(shape)
        self.band_wavelengths_nm = check_band_wavelengths(band_wavelengths_nm)
        nb = self.band_wavelengths_nm.size
        self.n_output_bands: int = nb
        self.frame_time_s = check_positive_finite(frame_time_s, "frame_time_s")
        binning = self.energy_binning = EnergyBinning(
            self.band_wavelengths_nm,
            resolving_power=resolving_power,
            reference_wavelength_nm=reference_wavelength_nm,
            resolution_scaling=resolution_scaling,
            band_edges_nm=band_edges_nm,
            band_widths_nm=band_widths_nm,
            channels=channels,
        )
        self.resolving_power = binning.resolving_power
        self.reference_wavelength_nm = binning.reference_wavelength_nm
        self.resolution_scaling = binning.resolution_scaling
        self.channels = binning.channels
        self.band_edges_nm, self.band_widths_nm = binning.band_edges_nm, binning.band_widths_nm
        self.resolving_power_per_band = binning.resolving_power_per_band
        self.confusion_matrix: np.ndarray = binning.confusion_matrix
        self.band_confusion = binning.band_confusion
        self.dead_time_s = (
            check_non_negative_finite(dead_time_us, "dead_time_us", "; use 0 for no dead time")
            * 1e-6
        )

        self.quantum_efficiency = qe = _check_quantum_efficiency(quantum_efficiency, nb)
        self.n_input_channels: int = nb if self.channels is None else self.channels.n_channels
        self.input_qe = qe if self.channels is None else qe[self.channels.band]
        defects = self.pixel_defects = PixelDefects.draw(
            self.shape, pixel_yield, hot_pixel_fraction, hot_pixel_rate_hz, dark_count_rate_hz, rng
        )
        self.pixel_yield, self.hot_pixel_fraction = defects.pixel_yield, defects.hot_pixel_fraction
        self.hot_pixel_rate_hz = defects.hot_pixel_rate_hz
        self.dark_count_rate_hz = defects.dark_count_rate_hz
        self.alive_mask, self.hot_mask = defects.alive_mask, defects.hot_mask
        self.count_rate_limit = CountRateLimit(
            max_count_rate_hz, self.frame_time_s, count_rate_model
        )

    def _false_counts(self) -> np.ndarray:
        return self.pixel_defects.false_counts_per_band(self.frame_time_s, self.n_output_bands)

    def expected_counts(self, photons: np.ndarray) -> np.ndarray:
        """Mean detected counts per frame (noiseless).

        Parameters
        ----------
        photons : numpy.ndarray
            ``(band, y, x)`` mean photons arriving per pixel per frame.

        Returns
        -------
        numpy.ndarray
            ``(band, y, x)`` mean detected counts per pixel per frame, band = measured
            band.
        """
        return self._after_readout(self._events(photons))

    def _events(self, photons: np.ndarray) -> np.ndarray:
        """Mean events per bin reaching the readout (before its count-rate limit)."""
        return self._event_parts(photons).mean

    def _event_parts(self, photons: np.ndarray) -> MeanEvents:
        """The mean events of constant light, with their dead-time statistics."""
        p = check_photons(photons, (self.n_input_channels, *self.shape))
        registered = self.input_qe[:, None, None] * p
        measured = np.tensordot(self.confusion_matrix, registered, axes=([0], [0]))
        fano = None
        if self.dead_time_s > 0.0:
            rate = registered.sum(axis=0) / self.frame_time_s
            measured = measured / (1.0 + rate * self.dead_time_s)
            fano = dead_time_fano(rate, self.dead_time_s)
        return MeanEvents(measured, self._false_counts(), self.alive_mask, fano)

    def _after_readout(self, events: np.ndarray) -> np.ndarray:
        """Mean counts the readout keeps of mean ``events`` (its count-rate limit)."""
        if not self.count_rate_limit.active:
            return events
        return events * self.count_rate_limit.kept_fraction(events.sum(axis=0))[None]

    def _draw(self, events: MeanEvents, rng: np.random.Generator) -> np.ndarray:
        """Counts around mean ``events``, then the readout's limit.

        Without dead time, Poisson. With it, each pixel's photon total is drawn with
        its dead-time variance (a Poisson deviation shrunk by ``sqrt(F)`` about the
        mean, rounded stochastically to a whole count: mean kept, at most 1/4 count^2
        added) and shared among the bins multinomially, as a real pixel's photons are:
        the bins get their variances and their anticorrelation
        (:meth:`count_anticorrelation`). Dark and hot-pixel counts stay Poisson.
        """
        if events.fano is None:
            counts = rng.poisson(events.mean)
        else:
            photons = events.photons
            mean = photons.sum(axis=0)
            total = mean + (rng.poisson(mean) - mean) * np.sqrt(events.fano)
            total = round_stochastically(np.maximum(total, 0.0), rng)
            share = np.divide(
                photons, mean, out=np.full_like(photons, 1.0 / photons.shape[0]), where=mean > 0
            )
            share = np.moveaxis(share, 0, -1)
            share = share / share.sum(axis=-1, keepdims=True)
            counts = np.moveaxis(rng.multinomial(total, share), -1, 0)
            counts = counts + rng.poisson(events.false * events.alive)
        if not self.count_rate_limit.active:
            return counts.astype(np.float64)
        return self.count_rate_limit.apply_to_counts(counts, rng)

    def count_variance(self, counts: np.ndarray) -> np.ndarray:
        """Variance of each pixel's count about its mean ``counts``, no read noise.

        Poisson (the counts themselves) without dead time. With it, each bin's mean
        times its dead-time factor (:func:`~soapy_pwfs.detectors.dead_time.
        bin_variance_factor`) for *constant* light, the pixel's total rate inferred from
        its counts (``1 / (1 + n tau) = 1 - m tau / T``); a modulated sensor's pixels
        are not lit constantly: use :meth:`count_variance_modulated` there.
        """
        counts = np.asarray(counts, dtype=float)
        if self.dead_time_s <= 0.0:
            return counts
        photons, fano = self._constant_light_fano(counts)
        return photons * bin_variance_factor(photons, fano) + (counts - photons)

    def _constant_light_fano(self, counts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Each bin's photons (the counts less dark and hot-pixel counts) and each
        pixel's Fano factor, its rate inferred from its counts: ``1 / (1 + n tau) =
        1 - m tau / T`` for constant light."""
        photons = np.clip(counts - self._false_counts() * self.alive_mask, 0.0, None)
        live = np.clip(1.0 - photons.sum(axis=0) * self.dead_time_s / self.frame_time_s, 0, 1)
        return photons, live**2

    def count_anticorrelation(self, counts: np.ndarray) -> np.ndarray | None:
        """Per-pixel vector ``u`` (bin, y, x) with ``Cov(N_a, N_b) = -u_a u_b`` between
        the energy bins of one pixel (``a != b``; the diagonal is :meth:`count_variance`
        plus ``u_a**2``), for constant light; None without dead time.

        A pixel's total is sub-Poisson (Fano factor F) and its photons are shared among
        the bins independently of the dead time, so
        ``Cov(N_a, N_b) = p_a p_b (Var N - E N) = -r_a r_b (1 - F) / M`` with ``r`` the
        bins' photons and ``M`` their sum: ``u = r sqrt((1 - F) / M)``.
        """
        if self.dead_time_s <= 0.0:
            return None
        return bin_anticorrelation(*self._constant_light_fano(np.asarray(counts, dtype=float)))

    def detect(self, photons: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """One Poisson frame of detected counts.

        Parameters
        ----------
        photons : numpy.ndarray
            ``(band, y, x)`` mean photons arriving per pixel per frame.
        rng : numpy.random.Generator
            Source of the photon noise.

        Returns
        -------
        numpy.ndarray
            ``(band, y, x)`` integer counts stored as float64; no read noise.
        """
        rng = check_rng(rng)
        return self._draw(self._event_parts(photons), rng)


def _check_quantum_efficiency(
    quantum_efficiency: float | Sequence[float], n_bands: int
) -> np.ndarray:
    """One detection probability per band, each in [0, 1]."""
    qe = np.asarray(quantum_efficiency, dtype=np.float64)
    if qe.ndim == 0:
        qe = np.full(n_bands, float(qe))
    if qe.shape != (n_bands,):
        raise ValueError(
            f"quantum_efficiency must be a scalar or have one value per band ({n_bands}) "
            f"(got shape {qe.shape})"
        )
    if np.any(~((qe >= 0.0) & (qe <= 1.0))):
        raise ValueError(
            f"quantum_efficiency must be in [0, 1] (got {qe.tolist()}); it is a "
            "detection probability, not a percentage"
        )
    return qe
