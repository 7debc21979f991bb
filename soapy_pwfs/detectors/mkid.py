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
from dataclasses import dataclass

import numpy as np

from soapy_pwfs.detectors.band_confusion import _check_band_wavelengths
from soapy_pwfs.detectors.checks import (
    check_non_negative_finite,
    check_photons,
    check_point_photons,
    check_positive_finite,
    check_rng,
    check_shape,
)
from soapy_pwfs.detectors.count_rate import CountRateLimit, CountRateModel
from soapy_pwfs.detectors.dead_time import (
    bin_variance_factor,
    dead_time_fano,
    modulated_detected_photons,
)
from soapy_pwfs.detectors.energy import ResolutionScaling, SpectralChannels
from soapy_pwfs.detectors.energy_binning import EnergyBinning
from soapy_pwfs.detectors.photon_list import draw_photon_list
from soapy_pwfs.detectors.photon_stream import PhotonStream
from soapy_pwfs.detectors.pixel_defects import PixelDefects

__all__ = ["MKIDDetector"]


class MKIDDetector:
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
        self.band_wavelengths_nm = _check_band_wavelengths(band_wavelengths_nm)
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

    def _event_parts(self, photons: np.ndarray) -> _Events:
        """The mean events of constant light, with their dead-time statistics."""
        p = check_photons(photons, (self.n_input_channels, *self.shape))
        registered = self.input_qe[:, None, None] * p
        measured = np.tensordot(self.confusion_matrix, registered, axes=([0], [0]))
        fano = None
        if self.dead_time_s > 0.0:
            rate = registered.sum(axis=0) / self.frame_time_s
            measured = measured / (1.0 + rate * self.dead_time_s)
            fano = dead_time_fano(rate, self.dead_time_s)
        return _Events(measured, self._false_counts(), self.alive_mask, fano)

    def _after_readout(self, events: np.ndarray) -> np.ndarray:
        """Mean counts the readout keeps of mean ``events`` (its count-rate limit)."""
        if not self.count_rate_limit.active:
            return events
        return events * self.count_rate_limit.kept_fraction(events.sum(axis=0))[None]

    def _draw(self, events: _Events, rng: np.random.Generator) -> np.ndarray:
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
            total = _round_stochastically(np.maximum(total, 0.0), rng)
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
        return _anticorrelation(*self._constant_light_fano(np.asarray(counts, dtype=float)))

    def count_anticorrelation_modulated(
        self,
        point_photons: np.ndarray,
        point_channel: np.ndarray,
        slice_points: np.ndarray,
        slice_fraction: np.ndarray,
    ) -> np.ndarray | None:
        """:meth:`count_anticorrelation` for modulated light (each slice's Fano factor,
        as :meth:`count_variance_modulated`); None without dead time."""
        events = self._modulated_parts(point_photons, point_channel, slice_points, slice_fraction)
        return None if events.fano is None else _anticorrelation(events.photons, events.fano)

    def count_variance_modulated(
        self,
        point_photons: np.ndarray,
        point_channel: np.ndarray,
        slice_points: np.ndarray,
        slice_fraction: np.ndarray,
    ) -> np.ndarray:
        """Variance of each pixel's count per frame of modulated light, as
        :meth:`expected_counts_modulated` takes it: each slice's dead-time Fano factor
        (:func:`~soapy_pwfs.detectors.dead_time.modulated_dead_time_counts`), then the
        energy bins' share (:func:`~soapy_pwfs.detectors.dead_time.
        bin_variance_factor`); dark and hot-pixel counts Poisson. Without dead time,
        the expected counts (Poisson). The readout's count-rate limit is not in it."""
        events = self._modulated_parts(point_photons, point_channel, slice_points, slice_fraction)
        return events.variance()

    def expected_counts_modulated(
        self,
        point_photons: np.ndarray,
        point_channel: np.ndarray,
        slice_points: np.ndarray,
        slice_fraction: np.ndarray,
    ) -> np.ndarray:
        """Mean detected counts per frame with the dead time applied point by point.

        The frame model of a modulated sensor: the dead-time loss follows the
        instantaneous rate of each pixel through the modulation cycle
        (:func:`~soapy_pwfs.detectors.dead_time.modulated_dead_time_counts`); without
        dead time it equals :meth:`expected_counts` of the cycle-mean photons.

        Parameters
        ----------
        point_photons : numpy.ndarray
            ``(n_points, y, x)`` mean photons per frame arriving from each modulation
            point of each channel *if it lasted the whole frame* (its image times the
            channel's photons; the mean over a channel's points is the channel's
            cycle image).
        point_channel : numpy.ndarray
            ``(n_points,)`` channel of each point.
        slice_points, slice_fraction : numpy.ndarray
            The modulation's time slices: the point each channel shows in each slice
            and the slice durations / frame time
            (:func:`~soapy_pwfs.optics.submodulation.modulation_slices`).

        Returns
        -------
        numpy.ndarray
            ``(band, y, x)`` mean detected counts per pixel per frame (measured band).
        """
        return self._after_readout(
            self._modulated_events(point_photons, point_channel, slice_points, slice_fraction)
        )

    def _modulated_events(self, point_photons, point_channel, slice_points, slice_fraction):
        """Mean events per bin through the modulation cycle (before the readout)."""
        return self._modulated_parts(
            point_photons, point_channel, slice_points, slice_fraction
        ).mean

    def _modulated_parts(
        self, point_photons, point_channel, slice_points, slice_fraction
    ) -> _Events:
        """The mean events of modulated light, with their dead-time statistics."""
        points, channel = check_point_photons(
            point_photons, point_channel, self.shape, self.n_input_channels
        )
        registered = self.input_qe[channel][:, None, None] * points
        detected, fano = modulated_detected_photons(
            registered,
            channel,
            self.n_input_channels,
            slice_points,
            slice_fraction,
            self.frame_time_s,
            self.dead_time_s,
            with_fano=True,
        )
        measured = np.tensordot(self.confusion_matrix, detected, axes=([0], [0]))
        return _Events(
            measured, self._false_counts(), self.alive_mask, fano if self.dead_time_s > 0 else None
        )

    def detect_modulated(
        self,
        point_photons: np.ndarray,
        point_channel: np.ndarray,
        slice_points: np.ndarray,
        slice_fraction: np.ndarray,
        rng: np.random.Generator,
    ) -> np.ndarray:
        """One Poisson frame around :meth:`expected_counts_modulated` (the readout's
        count-rate limit drawn on the counts)."""
        rng = check_rng(rng)
        events = self._modulated_parts(point_photons, point_channel, slice_points, slice_fraction)
        return self._draw(events, rng)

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

    def photon_stream(
        self, sample_period_s: float = 1e-6, chunk_photons: int = 2**18
    ) -> PhotonStream:
        """The time-resolved read-out of this array
        (:class:`~soapy_pwfs.detectors.photon_stream.PhotonStream`): the MKID is a
        ``PhotonCounter`` (:mod:`soapy_pwfs.families.protocols`)."""
        return PhotonStream(self, sample_period_s, chunk_photons)

    def photon_list(
        self, photons: np.ndarray, rng: np.random.Generator, t0_s: float = 0.0
    ) -> np.ndarray:
        """Draw the detected photon events of one frame.

        Parameters
        ----------
        photons : numpy.ndarray
            ``(band, y, x)`` mean photons arriving per pixel per frame.
        rng : numpy.random.Generator
            Source of all randomness (counts, times, energy errors).
        t0_s : float
            Start time of the frame [s]; arrival times are uniform in
            ``[t0_s, t0_s + frame_time_s)``.

        Returns
        -------
        numpy.ndarray
            Time-sorted events of :data:`~soapy_pwfs.detectors.photon_list.PHOTON_DTYPE`,
            dead time applied exactly, dark and hot-pixel events included (see
            :func:`~soapy_pwfs.detectors.photon_list.draw_photon_list`).
        """
        rng = check_rng(rng)
        if self.count_rate_limit.active:
            raise ValueError(
                "max_count_rate_hz: the photon list has no model of the readout's count-rate "
                "limit yet; use .inf for photon lists (the frame model applies it)"
            )
        p = check_photons(photons, (self.n_input_channels, *self.shape))
        t0 = float(t0_s)
        if not math.isfinite(t0):
            raise ValueError(f"t0_s must be finite (got {t0_s!r})")
        return draw_photon_list(
            self.input_qe[:, None, None] * p * self.alive_mask,
            (self._false_counts() * self.n_output_bands).ravel(),
            self.frame_time_s,
            self.dead_time_s,
            self.energy_binning,
            rng,
            t0,
        )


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


@dataclass(frozen=True)
class _Events:
    """Mean events per bin of one frame, split as their statistics differ.

    ``photons``: detected photons per bin (dead time applied, dead pixels removed);
    ``false``: dark and hot-pixel counts per bin (Poisson, no dead time); ``fano``:
    each pixel's dead-time Fano factor, None without dead time.
    """

    registered: np.ndarray
    false: np.ndarray
    alive: np.ndarray
    fano: np.ndarray | None

    @property
    def photons(self) -> np.ndarray:
        return self.registered * self.alive

    @property
    def mean(self) -> np.ndarray:
        return (self.registered + self.false) * self.alive

    def variance(self) -> np.ndarray:
        """Each bin's count variance (Poisson without dead time)."""
        if self.fano is None:
            return self.mean
        return self.photons * bin_variance_factor(self.registered, self.fano) + (
            self.false * self.alive
        )


def _anticorrelation(photons: np.ndarray, fano: np.ndarray) -> np.ndarray:
    """``r sqrt((1 - F) / M)`` per bin (see :meth:`MKIDDetector.count_anticorrelation`)."""
    total = photons.sum(axis=0)
    scale = np.sqrt(np.divide(1.0 - fano, total, out=np.zeros_like(total), where=total > 0))
    return photons * scale[None]


def _round_stochastically(values: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Whole numbers with the mean of ``values`` (floor, plus one with the remainder's
    probability)."""
    floor = np.floor(values)
    return (floor + (rng.random(values.shape) < values - floor)).astype(np.int64)
