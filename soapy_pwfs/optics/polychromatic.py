"""Polychromatic pyramid: several bands behind a single prism, one propagator.

A real tip-tilt modulator gives one angle on sky, so the modulation is shared in arcsec
and its radius in lambda/D scales as 1/lambda (:func:`~soapy_pwfs.optics.bands.band_modulations`).
Every band shares the phase grid, the pupil and the detector geometry: the pupil images
coincide on the detector (the prism here is achromatic; chromatic pupil dispersion is a
separate model). The bands are propagated together through one batched FFT plan.

With a :class:`~soapy_pwfs.optics.spectral.SpectralSampling` each band is a broadband
source: its wavelength samples (each a monochromatic pyramid with its own phase,
modulation radius, points and dispersion offset) are the "bands" of the one shared
propagator, and a band's image is the photon-weighted sum of its samples' images. The
samples are the *channels* a detector receives (:meth:`PolychromaticPyramid.channel_intensities`).
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence

import numpy as np

from soapy_pwfs.errors import ParameterError
from soapy_pwfs.optics.bands import BandModulation, band_modulations
from soapy_pwfs.optics.fft import FFTBackend
from soapy_pwfs.optics.geometry import PyramidGeometry, circular_pupil
from soapy_pwfs.optics.pyramid import DEFAULT_CHUNK_BYTES, Method, PyramidPropagator
from soapy_pwfs.optics.spectral import SpectralSampling


class PyramidBand:
    """One band of a :class:`PolychromaticPyramid`: its numbers and its PSF, no
    propagator of its own.

    Parameters
    ----------
    modulation : BandModulation
        Wavelength, modulation radius and points of the band.
    propagator : PyramidPropagator
        The sensor's shared propagator.
    index : int
        Position of the band in the propagator.
    """

    def __init__(self, modulation: BandModulation, propagator: PyramidPropagator, index: int):
        self.modulation = modulation
        self.propagator = propagator
        self.index = int(index)

    @property
    def wavelength_nm(self) -> float:
        """Band centre, nm."""
        return self.modulation.wavelength_nm

    @property
    def modulation_lambda_over_d(self) -> float:
        """Modulation radius, lambda/D at this band."""
        return self.modulation.modulation_lambda_over_d

    @property
    def n_modulation_points(self) -> int:
        """Points on the modulation circle."""
        return self.modulation.n_modulation_points

    def focal_intensity(self, opd_nm: np.ndarray) -> np.ndarray:
        """Modulated PSF at the pyramid tip (centred, summing to 1), for figures."""
        return self.propagator.focal_intensity(opd_nm, band=self.index)


class PolychromaticPyramid:
    """Pyramid sensor observing several wavelength bands at once.

    Parameters
    ----------
    wavelengths_nm : sequence of float
        Band centres, nm, strictly increasing.
    diameter_m : float
        Telescope diameter, m.
    modulation_arcsec : float
        Modulation radius on sky, arcsec, shared by all bands.
    geometry : PyramidGeometry
        Shared sampling.
    pupil : numpy.ndarray, optional
        (n_phase, n_phase) pupil amplitude.
    central_obstruction : float
        Used only when ``pupil`` is not given.
    n_modulation_points : int or sequence of int, optional
        One count for all bands or one per band; default the spacing rule of each band.
    backend : FFTBackend, optional
    method, kernels, chunk_bytes
        As for :class:`~soapy_pwfs.optics.pyramid.Pyramid`.
    pupil_offset_px : sequence of float, optional
        Chromatic pupil offset of each band (detector px along x and y, positive away
        from the axis), applied as a per-band face tilt; with ``spectral_sampling``
        one per sample. None: achromatic prism.
    modulation_spacing_lambda_over_d : float
        Largest spacing of the default modulation points along the circle, lambda/D.
    modulations, channel_modulations : sequence of BandModulation, optional
        The bands' and the channels' modulation (radius, points), when the caller has
        them already (the pyramid member computes them once for the plan); default:
        computed here from the arguments above, by the same rule.
    spectral_sampling : SpectralSampling, optional
        Wavelength samples inside each band and their photon shares; its band centres
        must be ``wavelengths_nm``. Each sample gets the modulation radius of its own
        wavelength and points from the same rule as a band (``n_modulation_points``
        given per band applies to every sample of that band). None: each band at its
        centre (the same as one sample per band, bit for bit).
    """

    def __init__(
        self,
        wavelengths_nm: Sequence[float],
        diameter_m: float,
        modulation_arcsec: float,
        geometry: PyramidGeometry,
        pupil: np.ndarray | None = None,
        central_obstruction: float = 0.0,
        n_modulation_points: int | Sequence[int] | None = None,
        backend: FFTBackend | None = None,
        method: Method = "separable",
        kernels: str = "numba",
        chunk_bytes: int = DEFAULT_CHUNK_BYTES,
        pupil_offset_px: Sequence[float] | None = None,
        modulation_spacing_lambda_over_d: float = 1.0,
        spectral_sampling: SpectralSampling | None = None,
        modulations: Sequence[BandModulation] | None = None,
        channel_modulations: Sequence[BandModulation] | None = None,
    ) -> None:
        waves = [float(w) for w in wavelengths_nm]
        if not waves:
            raise ParameterError("wavelengths_nm", "needs at least one band")
        if any(b <= a for a, b in itertools.pairwise(waves)):
            raise ParameterError(
                "wavelengths_nm", f"must be strictly increasing, one entry per band (got {waves})"
            )
        sampling = _check_sampling(spectral_sampling, waves)
        if modulations is None:
            modulations = band_modulations(
                waves,
                diameter_m,
                modulation_arcsec,
                geometry,
                n_modulation_points,
                modulation_spacing_lambda_over_d,
            )
        # The propagator's "bands" are the channels: the bands themselves, or every
        # wavelength sample of every band.
        if channel_modulations is None and sampling is None:
            channel_modulations = modulations
        elif channel_modulations is None:
            channel_modulations = band_modulations(
                sampling.wavelengths_nm,
                diameter_m,
                modulation_arcsec,
                geometry,
                _points_per_sample(n_modulation_points, sampling),
                modulation_spacing_lambda_over_d,
            )
        channel_waves = waves if sampling is None else list(sampling.wavelengths_nm)
        if [m.wavelength_nm for m in modulations] != waves or [
            m.wavelength_nm for m in channel_modulations
        ] != [float(w) for w in channel_waves]:
            raise ParameterError(
                "modulations", "must be those of wavelengths_nm and of the spectral samples"
            )
        if pupil is None:
            pupil = circular_pupil(geometry.n_phase, central_obstruction)
        self.backend = backend if backend is not None else FFTBackend()
        self.geometry = geometry
        self.pupil = np.asarray(pupil, dtype=float)
        self.wavelengths_nm = np.asarray(waves)
        self.modulation_arcsec = float(modulation_arcsec)
        self.spectral_sampling = sampling
        self.propagator = PyramidPropagator(
            geometry,
            self.pupil,
            [m.wavelength_nm for m in channel_modulations],
            [m.modulation_lambda_over_d for m in channel_modulations],
            [m.n_modulation_points for m in channel_modulations],
            self.backend,
            method=method,
            kernels=kernels,
            chunk_bytes=chunk_bytes,
            pupil_offset_px=pupil_offset_px,
        )
        # A band's figures (focal_intensity) use its sample nearest the centre.
        index = range(len(waves)) if sampling is None else _central_samples(sampling)
        self.bands = tuple(
            PyramidBand(m, self.propagator, i) for m, i in zip(modulations, index, strict=True)
        )

    @property
    def n_bands(self) -> int:
        """Number of wavelength bands."""
        return len(self.bands)

    @property
    def n_channels(self) -> int:
        """Channels a detector receives: the bands, or all wavelength samples."""
        return int(self.propagator.n_bands)

    @property
    def channel_wavelengths_nm(self) -> np.ndarray:
        """Wavelength of each channel, nm."""
        return self.propagator.wavelengths_nm

    @property
    def band_of_channel(self) -> np.ndarray:
        """Band of each channel."""
        if self.spectral_sampling is None:
            return np.arange(self.n_bands)
        return self.spectral_sampling.band_of_sample

    @property
    def modulation_lambda_over_d(self) -> np.ndarray:
        """Modulation radius of each channel (each band without samples), lambda/D."""
        return self.propagator.modulation_lambda_over_d

    @property
    def n_modulation_points(self) -> np.ndarray:
        """Modulation points of each channel (each band without samples)."""
        return self.propagator.n_points

    @property
    def band_of_point(self) -> np.ndarray:
        """Channel of each modulation point, ``(n_points,)``, channel 0's first."""
        return self.propagator.band_of_point

    def intensity(self, opd_nm: np.ndarray) -> np.ndarray:
        """Noiseless detector images (band, y, x) for one OPD, each band summing to 1."""
        return self.intensities(opd_nm)[0]

    def intensities(self, opd_nm: np.ndarray) -> np.ndarray:
        """Noiseless detector images (N, band, y, x) for a stack of OPDs.

        A band with several wavelength samples is the photon-weighted sum of their
        images (:meth:`SpectralSampling.combine`).
        """
        images = self.propagator.intensities(opd_nm)
        if self.spectral_sampling is None:
            return images
        return self.spectral_sampling.combine(images)

    def channel_intensities(self, opd_nm: np.ndarray) -> np.ndarray:
        """Noiseless images (N, channel, y, x) of every channel, each summing to 1.

        The detector's input: multiply channel ``c`` by its photons (band photons x
        ``spectral_sampling.weights[c]``). Without samples the channels are the bands.
        """
        return self.propagator.intensities(opd_nm)

    def point_intensities(self, opd_nm: np.ndarray) -> np.ndarray:
        """Noiseless images (N, point, y, x) of every modulation point of every channel.

        Points of channel 0 first (``propagator.band_of_point`` names the channel of
        each), each summing to 1; see
        :meth:`~soapy_pwfs.optics.pyramid.PyramidPropagator.point_intensities`.
        """
        return self.propagator.point_intensities(opd_nm)


def _check_sampling(
    sampling: SpectralSampling | None, waves: list[float]
) -> SpectralSampling | None:
    """The sampling, or None when it is one sample per band at the band centres."""
    if sampling is None:
        return None
    if not np.array_equal(np.asarray(sampling.band_centres_nm, dtype=float), np.asarray(waves)):
        raise ParameterError(
            "spectral_sampling",
            f"its band centres {np.asarray(sampling.band_centres_nm).tolist()} must be "
            f"wavelengths_nm {waves}",
        )
    if sampling.is_band_centres and np.array_equal(sampling.wavelengths_nm, np.asarray(waves)):
        return None
    return sampling


def _points_per_sample(
    n_modulation_points: int | Sequence[int] | None, sampling: SpectralSampling
) -> int | list[int] | None:
    if n_modulation_points is None or np.isscalar(n_modulation_points):
        return n_modulation_points  # type: ignore[return-value]
    counts = list(n_modulation_points)  # type: ignore[arg-type]
    if len(counts) != sampling.n_bands:
        raise ParameterError(
            "n_modulation_points",
            f"needs one value per band ({sampling.n_bands}), got {len(counts)}",
        )
    return [counts[b] for b in sampling.band_of_sample]


def _central_samples(sampling: SpectralSampling) -> list[int]:
    out = []
    for b, centre in enumerate(sampling.band_centres_nm):
        idx = np.flatnonzero(sampling.band_of_sample == b)
        out.append(int(idx[np.argmin(np.abs(sampling.wavelengths_nm[idx] - centre))]))
    return out
