"""Polychromatic pyramid: several bands behind a single prism, one propagator.

A real tip-tilt modulator gives one angle on sky, so the modulation is shared in arcsec
and its radius in lambda/D scales as 1/lambda (:func:`~soapy_pwfs.optics.bands.band_modulations`).
Every band shares the phase grid, the pupil and the detector geometry: the pupil images
coincide on the detector (the prism here is achromatic; chromatic pupil dispersion is a
separate model). The bands are propagated together through one batched FFT plan.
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
        from the axis), applied as a per-band face tilt; None: achromatic prism.
    modulation_spacing_lambda_over_d : float
        Largest spacing of the default modulation points along the circle, lambda/D.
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
    ) -> None:
        waves = [float(w) for w in wavelengths_nm]
        if not waves:
            raise ParameterError("wavelengths_nm", "needs at least one band")
        if any(b <= a for a, b in itertools.pairwise(waves)):
            raise ParameterError(
                "wavelengths_nm", f"must be strictly increasing, one entry per band (got {waves})"
            )
        modulations = band_modulations(
            waves,
            diameter_m,
            modulation_arcsec,
            geometry,
            n_modulation_points,
            modulation_spacing_lambda_over_d,
        )
        if pupil is None:
            pupil = circular_pupil(geometry.n_phase, central_obstruction)
        self.backend = backend if backend is not None else FFTBackend()
        self.geometry = geometry
        self.pupil = np.asarray(pupil, dtype=float)
        self.wavelengths_nm = np.asarray(waves)
        self.modulation_arcsec = float(modulation_arcsec)
        self.propagator = PyramidPropagator(
            geometry,
            self.pupil,
            waves,
            [m.modulation_lambda_over_d for m in modulations],
            [m.n_modulation_points for m in modulations],
            self.backend,
            method=method,
            kernels=kernels,
            chunk_bytes=chunk_bytes,
            pupil_offset_px=pupil_offset_px,
        )
        self.bands = tuple(PyramidBand(m, self.propagator, i) for i, m in enumerate(modulations))

    @property
    def n_bands(self) -> int:
        """Number of wavelength bands."""
        return len(self.bands)

    @property
    def modulation_lambda_over_d(self) -> np.ndarray:
        """Modulation radius of each band, lambda/D."""
        return self.propagator.modulation_lambda_over_d

    @property
    def n_modulation_points(self) -> np.ndarray:
        """Modulation points of each band."""
        return self.propagator.n_points

    def intensity(self, opd_nm: np.ndarray) -> np.ndarray:
        """Noiseless detector images (band, y, x) for one OPD, each band summing to 1."""
        return self.propagator.intensities(opd_nm)[0]

    def intensities(self, opd_nm: np.ndarray) -> np.ndarray:
        """Noiseless detector images (N, band, y, x) for a stack of OPDs."""
        return self.propagator.intensities(opd_nm)
