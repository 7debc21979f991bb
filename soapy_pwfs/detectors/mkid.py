"""MKID (microwave kinetic inductance detector) array model.

An MKID pixel counts individual photons and measures the energy of each one with a
limited resolving power R = E / dE, so a polychromatic image is split into spectral
bands by the detector itself, with some leakage between neighbouring bands. There
is no read noise; the dominant non-idealities are the energy resolution, the dead
time after each detected photon, dead (unresonated) pixels, hot pixels and dark
counts.

Two models are offered:

* a frame model (:meth:`MKIDDetector.expected_counts`, :meth:`MKIDDetector.detect`)
  that works on mean photon numbers per frame and is what the AO loop uses;
* a photon-stream model (:meth:`MKIDDetector.photon_list`) that draws every photon
  with an arrival time and a measured wavelength, and applies the dead time exactly;
* a time-resolved stream (:class:`PhotonStream`) that does the same for successive
  time slices of any length, carrying each pixel's dead time across slices, with
  arrival times quantised to the read-out sample period and memory bounded by
  cutting bright slices into chunks.

The detector's input is one image per *channel*: a band (its light at the band
centre, the default) or, with :class:`~soapy_pwfs.detectors.energy.SpectralChannels`,
each wavelength sample of each band, whose photons have true wavelengths spread over
the sample's sub-interval; its output is one image per measured bin (band).

Wavelengths are in nm, times in s (dead time in us at the constructor), rates in
counts per second per pixel, counts in photons (detected events) per pixel per frame.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numba
import numpy as np

from soapy_pwfs.detectors.energy import (
    _FWHM_PER_SIGMA,
    HC_EV_NM,
    ResolutionScaling,
    SpectralChannels,
    _bin_probabilities,
    _check_positive_finite,
    _check_resolving_power,
    _check_scaling,
    band_rows,
    broadband_bin_edges,
    channel_confusion_matrix,
    measure_wavelengths,
    resolving_power_at,
)

__all__ = [
    "HC_EV_NM",
    "PHOTON_DTYPE",
    "MKIDDetector",
    "PhotonStream",
    "SpectralChannels",
    "band_confusion_matrix",
    "broadband_bin_edges",
    "dead_time_loss",
    "default_band_edges",
    "frame_from_photon_list",
    "modulated_dead_time_counts",
    "resolving_power_at",
]


#: Record layout returned by :meth:`MKIDDetector.photon_list`: ``band`` is the measured
#: bin, ``wavelength_nm`` the photon's true wavelength (NaN for a dark or hot-pixel
#: event, which is no photon) and ``measured_wavelength_nm`` what the MKID reads.
PHOTON_DTYPE = np.dtype(
    [
        ("time_s", np.float64),
        ("y", np.int32),
        ("x", np.int32),
        ("band", np.int32),
        ("wavelength_nm", np.float64),
        ("measured_wavelength_nm", np.float64),
    ]
)


# --------------------------------------------------------------------------- helpers


def _check_non_negative_finite(value: float, name: str, hint: str = "") -> float:
    value = float(value)
    if not (math.isfinite(value) and value >= 0.0):
        raise ValueError(f"{name} must be a finite number >= 0 (got {value!r}){hint}")
    return value


def _check_band_wavelengths(band_wavelengths_nm: Sequence[float]) -> np.ndarray:
    wl = np.asarray(band_wavelengths_nm, dtype=np.float64)
    if wl.ndim != 1 or wl.size == 0:
        raise ValueError(
            "band_wavelengths_nm must be a non-empty 1-D sequence of band centre "
            f"wavelengths in nm (got shape {wl.shape})"
        )
    if not np.all(np.isfinite(wl)) or np.any(wl <= 0.0):
        raise ValueError(f"band_wavelengths_nm must all be finite and > 0 nm (got {wl.tolist()})")
    if np.any(np.diff(wl) <= 0.0):
        raise ValueError(
            "band_wavelengths_nm must be strictly ascending and distinct "
            f"(got {wl.tolist()}); sort them from blue to red"
        )
    return wl


def _check_rng(rng: object, name: str = "rng") -> np.random.Generator:
    if not isinstance(rng, np.random.Generator):
        raise TypeError(
            f"{name} must be a numpy.random.Generator (got {type(rng).__name__}); "
            "create one with numpy.random.default_rng(seed)"
        )
    return rng


def default_band_edges(band_wavelengths_nm: Sequence[float]) -> np.ndarray:
    """Measured-band bin edges at the midpoints between adjacent band centres.

    Parameters
    ----------
    band_wavelengths_nm : sequence of float
        Band centre wavelengths [nm], strictly ascending, > 0.

    Returns
    -------
    numpy.ndarray
        ``(n_bands + 1,)`` edges [nm]; the outer edges are 0 and +inf so that the
        bins cover every measured energy.
    """
    wl = _check_band_wavelengths(band_wavelengths_nm)
    mid = 0.5 * (wl[1:] + wl[:-1])
    return np.concatenate(([0.0], mid, [np.inf]))


def _check_band_edges(band_edges_nm: Sequence[float] | None, wl: np.ndarray) -> np.ndarray:
    if band_edges_nm is None:
        return default_band_edges(wl)
    edges = np.asarray(band_edges_nm, dtype=np.float64)
    if edges.shape != (wl.size + 1,):
        raise ValueError(
            f"band_edges_nm must have len(band_wavelengths_nm) + 1 = {wl.size + 1} "
            f"entries (got shape {edges.shape})"
        )
    if np.any(np.isnan(edges)) or edges[0] < 0.0 or np.any(np.diff(edges) <= 0.0):
        raise ValueError(
            "band_edges_nm must be >= 0 nm and strictly ascending "
            f"(got {edges.tolist()}); use 0 and inf as outer edges to cover all energies"
        )
    # Each band must be measured, at perfect resolution, in its own bin; otherwise
    # the band index of the measured cube would not match the input band index.
    if np.any(wl <= edges[:-1]) or np.any(wl >= edges[1:]):
        raise ValueError(
            "band_edges_nm must bracket each band centre strictly "
            f"(edges {edges.tolist()}, centres {wl.tolist()}); put edge i below "
            "centre i and edge i+1 above it"
        )
    return edges


def band_confusion_matrix(
    band_wavelengths_nm: Sequence[float],
    band_edges_nm: Sequence[float] | None = None,
    resolving_power: float = math.inf,
    reference_wavelength_nm: float = 1000.0,
    resolution_scaling: ResolutionScaling = "constant_energy_width",
    band_widths_nm: Sequence[float] | None = None,
) -> np.ndarray:
    """Probability that a photon of one band is measured in each band bin.

    A photon of true energy E is measured with a Gaussian energy error of FWHM
    E / R(lambda), and is assigned to the bin whose wavelength range contains
    hc / E_measured. Without ``band_widths_nm`` every photon of a band has the band
    centre's energy; with it, the true wavelengths of band i are spread uniformly
    (a flat photon spectrum per nm) over ``centre_i -+ width_i / 2`` and the matrix
    is the average over them, so photons near a bin edge are misassigned even when
    the centres are far apart.

    Parameters
    ----------
    band_wavelengths_nm : sequence of float
        Band centre wavelengths [nm], strictly ascending, > 0.
    band_edges_nm : sequence of float or None
        ``n_bands + 1`` measured-bin edges [nm], ascending. Default: midpoints between
        centres, outer edges 0 and +inf. Photons measured outside finite outer edges
        are rejected, so their rows then sum to less than 1.
    resolving_power : float
        R0 at ``reference_wavelength_nm`` [dimensionless]; ``inf`` gives the identity.
    reference_wavelength_nm : float
        Wavelength at which R = R0 [nm].
    resolution_scaling : {"constant_energy_width", "constant_R", "fano"}
        Wavelength dependence of R, see :func:`resolving_power_at`.
    band_widths_nm : sequence of float or None
        Full width of each band's true spectrum [nm], one per band, each > 0 and
        < 2 x its centre. ``None`` (default): monochromatic bands at their centres.
        At infinite resolution the widths do not matter only if each band lies
        inside its own bin; otherwise the matrix is the fraction of each band
        inside each bin.

    Returns
    -------
    numpy.ndarray
        ``(n_true_band, n_measured_band)`` matrix C, C[i, j] = P(measured in j | band i).
    """
    wl = _check_band_wavelengths(band_wavelengths_nm)
    edges = _check_band_edges(band_edges_nm, wl)
    nb = wl.size
    widths = _check_band_widths(band_widths_nm, wl)
    if math.isinf(_check_resolving_power(resolving_power)):
        if widths is None:
            # Edges strictly bracket the centres, so each band lands in its own bin.
            return np.eye(nb)
        lo, hi = wl - 0.5 * widths, wl + 0.5 * widths
        overlap = np.minimum(hi[:, None], edges[None, 1:]) - np.maximum(
            lo[:, None], edges[None, :-1]
        )
        fraction = np.clip(overlap, 0.0, None) / widths[:, None]
        # A band inside its own bin (contiguous bands ending on the bin edges included,
        # up to round-off) is exactly the identity row, as without widths.
        fraction[fraction < _FRACTION_ROUND_OFF] = 0.0
        own = np.diag(fraction) > 1.0 - _FRACTION_ROUND_OFF
        fraction[own] = np.eye(nb)[own]
        return fraction
    lam_true, weights = _band_wavelength_nodes(
        wl, widths, resolving_power, reference_wavelength_nm, resolution_scaling
    )
    probabilities = _bin_probabilities(
        lam_true.ravel(), edges, resolving_power, reference_wavelength_nm, resolution_scaling
    ).reshape(*lam_true.shape, nb)
    return np.einsum("bk,bkj->bj", weights, probabilities)


def _check_band_widths(band_widths_nm: Sequence[float] | None, wl: np.ndarray) -> np.ndarray | None:
    if band_widths_nm is None:
        return None
    widths = np.asarray(band_widths_nm, dtype=np.float64)
    if widths.shape != wl.shape:
        raise ValueError(
            f"band_widths_nm must have one width per band ({wl.size}) (got shape {widths.shape})"
        )
    if not np.all(np.isfinite(widths)) or np.any(widths <= 0.0) or np.any(widths >= 2.0 * wl):
        raise ValueError(
            f"band_widths_nm must be finite, > 0 and < 2 x the band centre (got "
            f"{widths.tolist()} nm for centres {wl.tolist()} nm); use None for "
            "monochromatic bands"
        )
    return widths


#: Fractions of a band this small are round-off of band ends placed on bin edges.
_FRACTION_ROUND_OFF = 1e-9
#: Gauss-Legendre nodes per panel of the in-band wavelength integral.
_NODES_PER_PANEL = 8
#: Panels per energy-resolution sigma (in wavelength) across a band, and the cap.
_PANELS_PER_SIGMA = 2.0
_MAX_PANELS = 4096


def _band_wavelength_nodes(
    wl: np.ndarray,
    widths: np.ndarray | None,
    resolving_power: float,
    reference_wavelength_nm: float,
    resolution_scaling: ResolutionScaling,
) -> tuple[np.ndarray, np.ndarray]:
    """True wavelengths [nm] and weights (sum 1 per band) of a flat in-band spectrum.

    Composite Gauss-Legendre over each band, with panels no wider than half the
    narrowest wavelength sigma of the energy response, so that the step of the bin
    probability at a bin edge (width ~ sigma) is resolved. ``(n_bands, n_nodes)``.
    """
    if widths is None:
        return wl[:, None], np.ones((wl.size, 1))
    lo, hi = wl - 0.5 * widths, wl + 0.5 * widths
    # sigma_lambda / lambda = sigma_E / E = 1 / (R FWHM_PER_SIGMA); the narrowest
    # sigma of a band is at one of its ends.
    ends = np.concatenate((lo, hi))
    r_ends = resolving_power_at(ends, resolving_power, reference_wavelength_nm, resolution_scaling)
    sigma_min = np.min(ends / (r_ends * _FWHM_PER_SIGMA))
    n_panels = int(np.clip(np.ceil(_PANELS_PER_SIGMA * np.max(widths) / sigma_min), 4, _MAX_PANELS))
    x, w = np.polynomial.legendre.leggauss(_NODES_PER_PANEL)
    panel = (np.arange(n_panels)[:, None] + 0.5 * (x[None, :] + 1.0)).ravel() / n_panels
    weights = np.tile(w, n_panels) / (2.0 * n_panels)
    lam = lo[:, None] + (hi - lo)[:, None] * panel[None, :]
    return lam, np.broadcast_to(weights, lam.shape).copy()


def dead_time_loss(rate_hz: float | np.ndarray, dead_time_s: float) -> np.ndarray:
    """Detected rate of a non-paralyzable counter, m = n / (1 + n tau).

    Parameters
    ----------
    rate_hz : float or numpy.ndarray
        True incident event rate n [counts / s], >= 0.
    dead_time_s : float
        Dead time tau after each detected event [s], >= 0.

    Returns
    -------
    numpy.ndarray
        Detected rate m [counts / s], same shape as ``rate_hz``.
    """
    tau = _check_non_negative_finite(dead_time_s, "dead_time_s")
    n = np.asarray(rate_hz, dtype=np.float64)
    if np.any(~(n >= 0.0)):
        raise ValueError("rate_hz must be >= 0 counts/s everywhere")
    return n / (1.0 + n * tau)


def modulated_dead_time_counts(
    point_counts: np.ndarray,
    point_channel: np.ndarray,
    slice_points: np.ndarray,
    slice_fraction: np.ndarray,
    frame_time_s: float,
    dead_time_s: float,
) -> np.ndarray:
    """Detected registered photons of each channel when the light is modulated.

    A non-paralyzable counter keeps ``1 / (1 + n tau)`` of a *constant* rate ``n``;
    under modulation a pixel's rate changes through the cycle (the PSF sweeps the
    pyramid faces, so each pupil image is bright for part of the cycle), and since
    the loss grows faster than the rate, the cycle-mean rate under-counts it. The
    cycle is cut into time slices during which every channel shows one modulation
    point (piecewise-constant light, as the photon stream with one point per
    sub-step); the loss is applied slice by slice to the pixel's total rate and the
    slices are summed. Quasi-static within a slice (slices longer than ``tau``);
    checked against the photon stream (tests/test_dead_time_modulated.py).

    Parameters
    ----------
    point_counts : numpy.ndarray
        ``(n_points, y, x)`` registered photons (after QE) per frame of each point of
        each channel *if that point lasted the whole frame*.
    point_channel : numpy.ndarray
        ``(n_points,)`` channel of each point.
    slice_points : numpy.ndarray
        ``(n_slices, n_channels)`` point (row of ``point_counts``) each channel shows
        during each slice.
    slice_fraction : numpy.ndarray
        ``(n_slices,)`` duration of each slice / frame time, summing to 1.
    frame_time_s, dead_time_s : float
        Frame time and dead time [s].

    Returns
    -------
    numpy.ndarray
        ``(n_channels, y, x)`` detected registered photons per frame of each channel
        (before the energy binning).
    """
    from scipy.sparse import csr_matrix

    tau = _check_non_negative_finite(dead_time_s, "dead_time_s")
    frame = _check_positive_finite(frame_time_s, "frame_time_s")
    counts = np.asarray(point_counts, dtype=np.float64)
    channel = np.asarray(point_channel, dtype=np.int64)
    fraction = np.asarray(slice_fraction, dtype=np.float64)
    points = np.asarray(slice_points, dtype=np.int64)
    n_slices, n_channels = points.shape
    n_points = counts.shape[0]
    flat = counts.reshape(n_points, -1)
    # shows[s, p] = 1 when point p is lit during slice s (one point per channel).
    shows = csr_matrix(
        (np.ones(points.size), (np.repeat(np.arange(n_slices), n_channels), points.ravel())),
        shape=(n_slices, n_points),
    )
    rate = np.asarray(shows @ flat) / frame  # (slice, pixel): total registered rate
    live = fraction[:, None] / (1.0 + rate * tau)
    # Each point's photons are kept in the share of the frame it is lit, times the
    # live fraction of those slices.
    kept = np.asarray(shows.T @ live)  # (point, pixel)
    out = np.zeros((n_channels, flat.shape[1]))
    np.add.at(out, channel, flat * kept)
    return out.reshape(n_channels, *counts.shape[1:])


def frame_from_photon_list(
    photon_list: np.ndarray, shape: tuple[int, int], n_bands: int
) -> np.ndarray:
    """Histogram a photon list back into a ``(band, y, x)`` count cube.

    Parameters
    ----------
    photon_list : numpy.ndarray
        Structured array with at least the fields ``y``, ``x`` and ``band``
        (see :data:`PHOTON_DTYPE`).
    shape : tuple of int
        Detector shape ``(ny, nx)`` [pixels].
    n_bands : int
        Number of measured bands.

    Returns
    -------
    numpy.ndarray
        ``(n_bands, ny, nx)`` float64 counts per pixel.
    """
    ny, nx = (int(s) for s in shape)
    y = np.asarray(photon_list["y"], dtype=np.int64)
    x = np.asarray(photon_list["x"], dtype=np.int64)
    b = np.asarray(photon_list["band"], dtype=np.int64)
    if y.size and (
        y.min() < 0
        or y.max() >= ny
        or x.min() < 0
        or x.max() >= nx
        or b.min() < 0
        or b.max() >= n_bands
    ):
        raise ValueError(
            f"photon_list has coordinates outside shape={shape}, n_bands={n_bands}; "
            "pass the shape and band count of the detector that produced it"
        )
    flat = (b * ny + y) * nx + x
    counts = np.bincount(flat, minlength=n_bands * ny * nx)
    return counts.reshape(n_bands, ny, nx).astype(np.float64)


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


# --------------------------------------------------------------------------- detector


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
        Wavelength dependence of R, see :func:`resolving_power_at`.
    band_edges_nm : sequence of float or None
        ``n_bands + 1`` measured-bin edges [nm], ascending, bracketing each centre.
        Default: midpoints, outer edges 0 and +inf.
    band_widths_nm : sequence of float or None
        Full width of each band's true spectrum [nm] (flat per nm), one per band;
        photons near a bin edge are then misassigned, see
        :func:`band_confusion_matrix`. ``None``: monochromatic bands at their centres.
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

    Attributes
    ----------
    alive_mask : numpy.ndarray
        ``(ny, nx)`` bool, False for dead pixels.
    hot_mask : numpy.ndarray
        ``(ny, nx)`` bool, True for hot pixels (always alive).
    confusion_matrix : numpy.ndarray
        ``(n_input_channels, n_measured_band)``: P(measured bin | input channel), see
        :func:`band_confusion_matrix` (channels = bands) and
        :func:`~soapy_pwfs.detectors.energy.channel_confusion_matrix`.
    band_confusion : numpy.ndarray
        ``(n_true_band, n_measured_band)``: the band-confusion matrix (rows = true
        band; with channels, each row is the photon-weighted mean of its channels').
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
    ) -> None:
        if len(shape) != 2 or any(int(s) != s or int(s) < 1 for s in shape):
            raise ValueError(f"shape must be two positive integers (ny, nx) (got {shape!r})")
        self.shape: tuple[int, int] = (int(shape[0]), int(shape[1]))
        self.band_wavelengths_nm = _check_band_wavelengths(band_wavelengths_nm)
        nb = self.band_wavelengths_nm.size
        self.n_output_bands: int = nb
        self.frame_time_s = _check_positive_finite(frame_time_s, "frame_time_s")
        self.resolving_power = _check_resolving_power(resolving_power)
        self.reference_wavelength_nm = _check_positive_finite(
            reference_wavelength_nm, "reference_wavelength_nm"
        )
        _check_scaling(resolution_scaling)
        self.resolution_scaling = resolution_scaling
        self.channels = _check_channels(channels, nb, band_widths_nm)
        if self.channels is not None and band_edges_nm is None:
            band_edges_nm = broadband_bin_edges(*self.channels.band_ranges_nm())
        self.band_edges_nm = _check_band_edges(band_edges_nm, self.band_wavelengths_nm)
        self.band_widths_nm = _check_band_widths(band_widths_nm, self.band_wavelengths_nm)
        self.dead_time_s = (
            _check_non_negative_finite(dead_time_us, "dead_time_us", "; use 0 for no dead time")
            * 1e-6
        )

        pixel_yield = float(pixel_yield)
        if not (0.0 < pixel_yield <= 1.0):
            raise ValueError(
                f"pixel_yield must be in (0, 1] (got {pixel_yield!r}); it is the fraction "
                "of working pixels, use 1 for a perfect array"
            )
        self.pixel_yield = pixel_yield

        qe = np.asarray(quantum_efficiency, dtype=np.float64)
        if qe.ndim == 0:
            qe = np.full(nb, float(qe))
        if qe.shape != (nb,):
            raise ValueError(
                f"quantum_efficiency must be a scalar or have one value per band ({nb}) "
                f"(got shape {qe.shape})"
            )
        if np.any(~((qe >= 0.0) & (qe <= 1.0))):
            raise ValueError(
                f"quantum_efficiency must be in [0, 1] (got {qe.tolist()}); it is a "
                "detection probability, not a percentage"
            )
        self.quantum_efficiency = qe
        if self.channels is None:
            self.n_input_channels: int = nb
            self._input_qe = qe
        else:
            self.n_input_channels = self.channels.n_channels
            self._input_qe = qe[self.channels.band]

        hot_pixel_fraction = float(hot_pixel_fraction)
        if not (0.0 <= hot_pixel_fraction <= 1.0):
            raise ValueError(f"hot_pixel_fraction must be in [0, 1] (got {hot_pixel_fraction!r})")
        self.hot_pixel_fraction = hot_pixel_fraction
        self.hot_pixel_rate_hz = _check_non_negative_finite(hot_pixel_rate_hz, "hot_pixel_rate_hz")
        self.dark_count_rate_hz = _check_non_negative_finite(
            dark_count_rate_hz, "dark_count_rate_hz"
        )

        map_rng = np.random.default_rng(0) if rng is None else _check_rng(rng)
        self.alive_mask: np.ndarray = map_rng.random(self.shape) < pixel_yield
        self.hot_mask: np.ndarray = (map_rng.random(self.shape) < hot_pixel_fraction) & (
            self.alive_mask
        )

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
        self._bands_in_own_bins = self.band_widths_nm is None or np.array_equal(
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
        self._bands_in_own_bins = bool(
            np.all(own[np.arange(ch.n_channels), ch.band] > 1.0 - _FRACTION_ROUND_OFF)
        )

    # ------------------------------------------------------------------ frame model

    def _check_photons(self, photons: np.ndarray) -> np.ndarray:
        p = np.asarray(photons, dtype=np.float64)
        expected = (self.n_input_channels, *self.shape)
        if p.shape != expected:
            raise ValueError(
                f"photons must have shape (channel, y, x) = {expected} (got {p.shape})"
            )
        if not np.all(np.isfinite(p)) or np.any(p < 0.0):
            raise ValueError("photons must be finite and >= 0 (mean photons per pixel per frame)")
        return p

    def _false_counts_per_band(self) -> np.ndarray:
        """Mean dark + hot counts per pixel per band per frame, ``(y, x)``."""
        rate = self.dark_count_rate_hz + self.hot_pixel_rate_hz * self.hot_mask
        return rate * self.frame_time_s / self.n_output_bands * self.alive_mask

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
        p = self._check_photons(photons)
        registered = self._input_qe[:, None, None] * p
        measured = np.tensordot(self.confusion_matrix, registered, axes=([0], [0]))
        if self.dead_time_s > 0.0:
            rate = registered.sum(axis=0) / self.frame_time_s
            measured = measured / (1.0 + rate * self.dead_time_s)
        measured = measured + self._false_counts_per_band()
        return measured * self.alive_mask

    def count_variance(self, counts: np.ndarray) -> np.ndarray:
        """Variance of each pixel's count about its mean ``counts``: Poisson, no read
        noise (the counts themselves)."""
        return np.asarray(counts, dtype=float)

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
        (:func:`modulated_dead_time_counts`); without dead time it equals
        :meth:`expected_counts` of the cycle-mean photons.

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
        points = np.asarray(point_photons, dtype=np.float64)
        channel = np.asarray(point_channel, dtype=np.int64)
        if points.ndim != 3 or points.shape[1:] != self.shape or channel.shape != points.shape[:1]:
            raise ValueError(
                f"point_photons must be (point, {self.shape[0]}, {self.shape[1]}) with one "
                f"channel per point (got {points.shape} and {channel.shape})"
            )
        if channel.size and (channel.min() < 0 or channel.max() >= self.n_input_channels):
            raise ValueError(f"point_channel must index the {self.n_input_channels} channels")
        registered = self._input_qe[channel][:, None, None] * points
        if self.dead_time_s > 0.0:
            detected = modulated_dead_time_counts(
                registered,
                channel,
                slice_points,
                slice_fraction,
                self.frame_time_s,
                self.dead_time_s,
            )
        else:
            # Without dead time each point counts for its channel's share of the cycle.
            counts = np.bincount(channel, minlength=self.n_input_channels)[channel]
            detected = np.zeros((self.n_input_channels, *self.shape))
            np.add.at(detected, channel, registered / counts[:, None, None])
        measured = np.tensordot(self.confusion_matrix, detected, axes=([0], [0]))
        measured = measured + self._false_counts_per_band()
        return measured * self.alive_mask

    def detect_modulated(
        self,
        point_photons: np.ndarray,
        point_channel: np.ndarray,
        slice_points: np.ndarray,
        slice_fraction: np.ndarray,
        rng: np.random.Generator,
    ) -> np.ndarray:
        """One Poisson frame around :meth:`expected_counts_modulated`."""
        rng = _check_rng(rng)
        mean = self.expected_counts_modulated(
            point_photons, point_channel, slice_points, slice_fraction
        )
        return rng.poisson(mean).astype(np.float64)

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
        rng = _check_rng(rng)
        return rng.poisson(self.expected_counts(photons)).astype(np.float64)

    # ---------------------------------------------------------------- photon stream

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
            Structured array of :data:`PHOTON_DTYPE`, sorted by time: ``time_s`` [s],
            ``y``, ``x`` [pixel], ``band`` (measured band index) and
            ``wavelength_nm`` (measured wavelength [nm]; ``inf`` for a measured
            energy <= 0). Dark and hot-pixel events get a uniformly random band and
            that band's centre wavelength.

        Notes
        -----
        Each pixel starts the frame live; dead time is applied exactly (a photon
        arriving less than tau after the last detected photon of the same pixel is
        lost) to the photons only, matching the frame model. Photons measured
        outside finite outer band edges are rejected after causing dead time.
        """
        rng = _check_rng(rng)
        p = self._check_photons(photons)
        t0 = float(t0_s)
        if not math.isfinite(t0):
            raise ValueError(f"t0_s must be finite (got {t0_s!r})")
        nb = self.n_output_bands
        ny, nx = self.shape
        npix = ny * nx

        mean = self._input_qe[:, None, None] * p * self.alive_mask
        n_per = rng.poisson(mean).ravel()
        idx = np.repeat(np.arange(n_per.size), n_per)
        true_band = idx // npix
        pix = idx % npix
        t_local = rng.random(idx.size) * self.frame_time_s

        if self.dead_time_s > 0.0 and idx.size:
            keep = _non_paralyzable_keep(pix, t_local, self.dead_time_s, self.frame_time_s)
            true_band, pix, t_local = true_band[keep], pix[keep], t_local[keep]

        wl_true, wl_meas, band_meas = self._measure_wavelength(true_band, rng)
        ok = band_meas >= 0
        true_band, pix, t_local = true_band[ok], pix[ok], t_local[ok]
        wl_true, wl_meas, band_meas = wl_true[ok], wl_meas[ok], band_meas[ok]

        false_mean = (self._false_counts_per_band() * nb).ravel()
        if np.any(false_mean > 0.0):
            n_false = rng.poisson(false_mean)
            f_pix = np.repeat(np.arange(npix), n_false)
            f_band = rng.integers(0, nb, size=f_pix.size)
            f_t = rng.random(f_pix.size) * self.frame_time_s
            pix = np.concatenate((pix, f_pix))
            t_local = np.concatenate((t_local, f_t))
            band_meas = np.concatenate((band_meas, f_band))
            wl_meas = np.concatenate((wl_meas, self.band_wavelengths_nm[f_band]))
            wl_true = np.concatenate((wl_true, np.full(f_band.size, np.nan)))

        order = np.argsort(t_local, kind="stable")
        out = np.empty(order.size, dtype=PHOTON_DTYPE)
        out["time_s"] = t0 + t_local[order]
        out["y"] = pix[order] // nx
        out["x"] = pix[order] % nx
        out["band"] = band_meas[order]
        out["wavelength_nm"] = wl_true[order]
        out["measured_wavelength_nm"] = wl_meas[order]
        return out

    def _measure_wavelength(
        self, true_band: np.ndarray, rng: np.random.Generator
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """True and measured wavelengths [nm] and bin index (-1 outside all bins) of
        photons of the given input channels."""
        if self.channels is not None:
            return self._measure_channel_wavelength(true_band, rng)
        wl_true = self.band_wavelengths_nm[true_band]
        if math.isinf(self.resolving_power) and self._bands_in_own_bins:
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
                return (wl_true, *self._bin_of(wl_true))
        e_true = HC_EV_NM / wl_true
        sigma = e_true / (r_true * _FWHM_PER_SIGMA)
        e_meas = e_true + sigma * rng.standard_normal(true_band.size)
        with np.errstate(divide="ignore"):
            wl_meas = np.where(e_meas > 0.0, HC_EV_NM / np.maximum(e_meas, 0.0), np.inf)
        return (wl_true, *self._bin_of(wl_meas))

    def _measure_channel_wavelength(
        self, channel: np.ndarray, rng: np.random.Generator
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """A true wavelength from the channel's spectrum, a measured one with R."""
        ch = self.channels
        assert ch is not None
        wl_true = ch.draw_true_wavelengths(channel, rng)
        if math.isinf(self.resolving_power) and self._bands_in_own_bins:
            return wl_true, wl_true, ch.band[channel]
        wl_meas = measure_wavelengths(
            wl_true,
            rng,
            self.resolving_power,
            self.reference_wavelength_nm,
            self.resolution_scaling,
        )
        return (wl_true, *self._bin_of(wl_meas))

    def _bin_of(self, wl_meas: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``wl_meas`` and its bin index (-1 outside all bins; inf: the reddest)."""
        edges = self.band_edges_nm
        band = np.searchsorted(edges, wl_meas, side="right") - 1
        nb = self.n_output_bands
        if math.isinf(edges[-1]):
            band = np.where(np.isinf(wl_meas), nb - 1, band)
        band = np.where((band >= 0) & (band < nb), band, -1)
        return wl_meas, band


def _non_paralyzable_keep(pix: np.ndarray, t: np.ndarray, tau: float, span: float) -> np.ndarray:
    """Mask of events surviving a non-paralyzable dead time, per pixel.

    Every pixel's first event is detected; each detected event's successor is the
    first event of the same pixel at least ``tau`` later. Following these links
    from all pixels at once needs at most ``span / tau + 1`` vectorised steps,
    however high the incident rate.
    """
    # One sortable key per event; pixels are separated by more than tau so a
    # search for "t + tau" never lands inside the next pixel's events.
    stride = span + 2.0 * tau
    key = pix.astype(np.float64) * stride + t
    order = np.argsort(key, kind="stable")
    key_s = key[order]
    pix_s = pix[order]
    nxt = np.searchsorted(key_s, key_s + tau, side="left")
    in_range = nxt < key_s.size
    same_pix = np.zeros(key_s.size, dtype=bool)
    same_pix[in_range] = pix_s[nxt[in_range]] == pix_s[in_range]
    nxt = np.where(same_pix, nxt, -1)

    keep_s = np.zeros(key_s.size, dtype=bool)
    frontier = np.flatnonzero(np.r_[True, pix_s[1:] != pix_s[:-1]])
    while frontier.size:
        keep_s[frontier] = True
        frontier = nxt[frontier]
        frontier = frontier[frontier >= 0]
    keep = np.empty_like(keep_s)
    keep[order] = keep_s
    return keep


class PhotonStream:
    """Time-resolved read-out of an MKID array: the detected photons of successive slices.

    The caller gives, for each time slice ``[t, t + duration)``, the mean photons that
    arrive per band and pixel during it (the light may change from slice to slice:
    modulation sub-steps, turbulence). Photons are drawn per band and pixel (Poisson),
    at uniform continuous arrival times within the slice, pass the QE, make the pixel
    blind for the dead time (non-paralyzable, per pixel, carried across slices), get a
    measured energy (band confusion) and are reported at the read-out sample at which
    they arrived (``floor(t / sample_period) * sample_period``).

    Parameters
    ----------
    detector : MKIDDetector
        Pixels, bands, QE, energy resolution, dead time, dark and hot pixels.
    sample_period_s : float
        Read-out sample period [s] (1e-6: the 1 MHz MKID read-out).
    chunk_photons : int
        Largest number of photons drawn at once; a brighter slice is cut into equal
        sub-slices (exact: Poisson splitting), so memory stays bounded whatever the flux.

    Notes
    -----
    Dead time acts on the continuous arrival time (the resonator recovers in
    continuous time), so the detected rate follows m = n / (1 + n tau) exactly; only
    the reported time stamp is quantised. Dark and hot-pixel events do not cause dead
    time, as in :meth:`MKIDDetector.photon_list`.
    """

    def __init__(
        self, detector: MKIDDetector, sample_period_s: float = 1e-6, chunk_photons: int = 2**18
    ) -> None:
        self.detector = detector
        self.sample_period_s = _check_positive_finite(sample_period_s, "sample_period_s")
        if int(chunk_photons) < 1:
            raise ValueError(f"chunk_photons must be >= 1 (got {chunk_photons!r})")
        self.chunk_photons = int(chunk_photons)
        self._false_rate_hz = (
            (detector.dark_count_rate_hz + detector.hot_pixel_rate_hz * detector.hot_mask)
            * detector.alive_mask
        ).ravel()
        self.reset()

    def reset(self) -> None:
        """Every pixel live; no photon seen yet."""
        ny, nx = self.detector.shape
        self._live_from_s = np.full(ny * nx, -np.inf)
        self.photons_arrived = 0
        self.photons_lost_dead_time = 0

    def slice_events(
        self,
        photons: np.ndarray,
        t_start_s: float,
        duration_s: float,
        rng: np.random.Generator,
    ):
        """Detected events of one time slice, in time-sorted chunks.

        Parameters
        ----------
        photons : numpy.ndarray
            ``(band, y, x)`` mean photons arriving per pixel during the slice.
        t_start_s : float
            Start of the slice [s]; slices must be given in time order.
        duration_s : float
            Length of the slice [s], > 0.
        rng : numpy.random.Generator
            Source of all randomness.

        Yields
        ------
        numpy.ndarray
            Structured arrays of :data:`PHOTON_DTYPE` (``time_s`` quantised to the
            sample period), each sorted by time, consecutive in time.
        """
        det = self.detector
        rng = _check_rng(rng)
        p = det._check_photons(photons)
        duration = _check_positive_finite(duration_s, "duration_s")
        mean = (det._input_qe[:, None, None] * p * det.alive_mask).ravel()
        false_mean = self._false_rate_hz * duration
        total = float(mean.sum() + false_mean.sum())
        n_chunks = max(1, math.ceil(total / self.chunk_photons))
        step = duration / n_chunks
        if n_chunks > 1:
            mean = mean / n_chunks
            false_mean = false_mean / n_chunks
        for i in range(n_chunks):
            yield self._draw(mean, false_mean, float(t_start_s) + i * step, step, rng)

    def _draw(
        self,
        mean: np.ndarray,
        false_mean: np.ndarray,
        t0: float,
        span: float,
        rng: np.random.Generator,
    ) -> np.ndarray:
        det = self.detector
        nb = det.n_output_bands
        n_in = det.n_input_channels
        ny, nx = det.shape
        npix = ny * nx
        # Counts per (pixel, channel), pixel-major; the kernel dates them and applies
        # the dead time pixel by pixel in time order.
        counts = rng.poisson(mean.reshape(n_in, npix).T.ravel())
        total = int(counts.sum())
        per_pixel = counts.reshape(npix, n_in).sum(axis=1)
        scratch = np.empty(int(per_pixel.max()) + 1 if total else 1)
        t_local = np.empty(total)
        pix = np.empty(total, dtype=np.int64)
        true_band = np.empty(total, dtype=np.int64)
        kept, lost = _draw_pixel_events(
            rng, counts, n_in, span, t0, det.dead_time_s, self._live_from_s, scratch,
            t_local, pix, true_band,
        )  # fmt: skip
        self.photons_arrived += total
        self.photons_lost_dead_time += lost
        t_local, pix, true_band = t_local[:kept], pix[:kept], true_band[:kept]

        wl_true, wl_meas, band_meas = det._measure_wavelength(true_band, rng)
        ok = band_meas >= 0
        if not ok.all():
            pix, t_local, band_meas = pix[ok], t_local[ok], band_meas[ok]
            wl_true, wl_meas = wl_true[ok], wl_meas[ok]

        if np.any(false_mean > 0.0):
            n_false = rng.poisson(false_mean)
            f_pix = np.repeat(np.arange(npix), n_false)
            f_band = rng.integers(0, nb, size=f_pix.size)
            pix = np.concatenate((pix, f_pix))
            t_local = np.concatenate((t_local, rng.random(f_pix.size) * span))
            band_meas = np.concatenate((band_meas, f_band))
            wl_meas = np.concatenate((wl_meas, det.band_wavelengths_nm[f_band]))
            wl_true = np.concatenate((wl_true, np.full(f_band.size, np.nan)))

        # The tiny offset keeps a time on a sample boundary in its own sample despite
        # round-off. Two stable radix sorts on 16-bit keys, O(n): by the true time at
        # span / 2**15 resolution, then by sample, so events sharing a sample stay in
        # their order of arrival (the fixed-count builder cuts frames inside a sample).
        ticks = np.floor((t0 + t_local) / self.sample_period_s + 1e-9)
        offset = ticks - (ticks.min() if ticks.size else 0.0)
        if offset.size and offset.max() >= 2**15:
            order = np.argsort(t_local, kind="stable")
        else:
            fine = np.minimum(t_local * (2**15 / span), 2**15 - 1).astype(np.int16)
            order = np.argsort(fine, kind="stable")
            order = order[np.argsort(offset[order].astype(np.int16), kind="stable")]
        out = np.empty(order.size, dtype=PHOTON_DTYPE)
        out["time_s"] = ticks[order] * self.sample_period_s
        pix_sorted = pix[order]
        out["y"] = pix_sorted // nx
        out["x"] = pix_sorted % nx
        out["band"] = band_meas[order]
        out["wavelength_nm"] = wl_true[order]
        out["measured_wavelength_nm"] = wl_meas[order]
        return out


@numba.njit(cache=True, nogil=True)
def _draw_pixel_events(
    rng, counts, n_bands, span, t0, tau, live_from, scratch, out_t, out_pix, out_band
):  # pragma: no cover (numba)
    """Arrival times, band labels and non-paralyzable dead time, pixel by pixel.

    A pixel's ``n`` photons (``counts`` per band, pixel-major) get ``n`` sorted uniform
    times in ``[0, span)`` from ``n + 1`` exponential spacings (the order statistics,
    with no sort) and a random order of their band labels (an urn). A photon is
    detected if it arrives at or after the pixel's ``live_from`` (absolute time),
    which it then moves to ``t + tau``; ``live_from`` carries over to the next slice.
    Returns (events detected, photons lost to dead time).
    """
    kept = 0
    lost = 0
    remaining = np.empty(n_bands, dtype=np.int64)
    for p in range(live_from.size):
        n = 0
        for b in range(n_bands):
            remaining[b] = counts[p * n_bands + b]
            n += remaining[b]
        if n == 0:
            continue
        total = 0.0
        for i in range(n + 1):
            total += rng.exponential(1.0)
            scratch[i] = total
        scale = span / total
        live = live_from[p]
        left = n
        for i in range(n):
            band = 0
            if n_bands > 1:
                r = int(rng.random() * left)
                acc = remaining[0]
                while r >= acc:
                    band += 1
                    acc += remaining[band]
                remaining[band] -= 1
            left -= 1
            t = scratch[i] * scale
            if t0 + t >= live:
                out_t[kept] = t
                out_pix[kept] = p
                out_band[kept] = band
                kept += 1
                live = t0 + t + tau
            else:
                lost += 1
        live_from[p] = live
    return kept, lost
