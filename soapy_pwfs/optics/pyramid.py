"""Monochromatic pyramid wavefront sensor (Verinaud-style numerical model).

The five steps of the paper, for one wavelength:

1. the residual OPD (nm) on the phase grid becomes the phase ``2 pi OPD / lambda``;
2. a circular modulation of radius ``modulation_arcsec`` on sky moves the PSF around
   the pyramid tip;
3. an FFT gives the focal field at the tip;
4. the four-face pyramid phase mask, whose slopes put the pupil images
   ``pupil_separation_px`` apart, multiplies the focal field;
5. an inverse FFT and ``|.|^2`` give the pupil images, binned to detector pixels.

Step 2 is done by *shifting the analytic mask* rather than tilting the pupil:
``|IFFT(shift(F, m) * M)|^2 = |IFFT(F * M(v + m))|^2``. One forward FFT per band then
serves every modulation point, and each point costs one inverse FFT; all bands and
points go through one batched plan (docs/design.md, section 4). ``method="direct"`` keeps the
paper's literal tilt-the-pupil model as a reference.

``method="separable"`` (the default) computes exactly the same thing faster, with 1-D
transforms (the mask is separable). Each method lives in its own module under
:mod:`soapy_pwfs.optics.propagation`; they share one
:class:`~soapy_pwfs.optics.propagation.layout.PropagationLayout` (grids, pupil
placement, points, masks), and :class:`PyramidPropagator` only picks one.

Conventions. Focal samples are taken at half-integer frequencies, so the pyramid apex
falls between four pixels and no sample sits on an edge of the mask. The face seen by
focal coordinates with ``v_x > 0, v_y > 0`` images its pupil at ``(+s, +s)`` from the
detector centre, where ``s`` is :attr:`PyramidGeometry.pupil_shift_phase_px`. A positive
OPD gradient along +x moves the PSF towards +v_x.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Literal

import numpy as np

from soapy_pwfs.errors import ParameterError
from soapy_pwfs.optics.bands import (
    FIELD_MARGIN_LAMBDA_OVER_D,
    band_modulations,
    default_modulation_points,
    modulation_radius_lambda_over_d,
)
from soapy_pwfs.optics.fft import FFTBackend
from soapy_pwfs.optics.geometry import PyramidGeometry, bin_image, circular_pupil
from soapy_pwfs.optics.kernels import kernel_set
from soapy_pwfs.optics.propagation import METHODS, Propagation, PropagationLayout
from soapy_pwfs.optics.propagation.shifted_mask import items_per_chunk

Method = Literal["shifted_mask", "separable", "direct"]

#: Default bytes of FFT buffer per batched inverse transform (a few FFTs that stay in
#: the last-level cache while they are filled, transformed and accumulated).
DEFAULT_CHUNK_BYTES = 2**20

__all__ = [
    "DEFAULT_CHUNK_BYTES",
    "FIELD_MARGIN_LAMBDA_OVER_D",
    "Method",
    "Pyramid",
    "PyramidPropagator",
    "default_modulation_points",
    "modulation_radius_lambda_over_d",
]


class PyramidPropagator:
    """Batched noiseless propagation of several bands through one pyramid.

    This is the engine behind :class:`Pyramid` and
    :class:`~soapy_pwfs.optics.polychromatic.PolychromaticPyramid`; it is public for
    users who need the raw machinery. It builds the shared
    :class:`~soapy_pwfs.optics.propagation.layout.PropagationLayout` and hands it to
    the propagation method (``self.propagation``).

    Parameters
    ----------
    geometry : PyramidGeometry
        Shared sampling.
    pupil : numpy.ndarray
        (n_phase, n_phase) pupil amplitude.
    wavelengths_nm : sequence of float
        Band wavelengths.
    modulation_lambda_over_d : sequence of float
        Modulation radius of each band, lambda/D at that band.
    n_points : sequence of int
        Modulation points of each band.
    backend : FFTBackend
        FFT plans and precision.
    method : {"separable", "shifted_mask", "direct"}
        Separable shifted-mask model (default), the same with 2-D FFTs, or the reference
        tilted-pupil model.
    kernels : {"numba", "numpy"}
        Implementation of the field-writing, mask-filling and accumulation loops, on
        every method: "numpy" runs no compiled code.
    chunk_bytes : int
        FFT buffer size per batched inverse transform.
    point_subsets : sequence of sequence of int, optional
        Per band, the indices (0 .. n_points - 1, in order of angle on the circle) of
        the modulation points to propagate; default all. Images are then averaged
        over those points only, so each band still sums to 1: the image of one
        sub-step of the modulation cycle (the photon-stream mode).
    pupil_offset_px : sequence of float, optional
        Chromatic pupil offset of each band, detector px along x and along y (positive:
        away from the optical axis; :mod:`~soapy_pwfs.optics.dispersion`). It is applied
        as an extra tilt of every pyramid face for that band, as the prism's dispersion
        does. None (default) leaves the computation exactly as without dispersion.
    """

    def __init__(
        self,
        geometry: PyramidGeometry,
        pupil: np.ndarray,
        wavelengths_nm: Sequence[float],
        modulation_lambda_over_d: Sequence[float],
        n_points: Sequence[int],
        backend: FFTBackend,
        method: Method = "separable",
        kernels: str = "numba",
        chunk_bytes: int = DEFAULT_CHUNK_BYTES,
        point_subsets: Sequence[Sequence[int]] | None = None,
        pupil_offset_px: Sequence[float] | None = None,
    ) -> None:
        if method not in METHODS:
            raise ParameterError(
                "method",
                f"must be 'separable', 'shifted_mask' or 'direct' (got {method!r})",
            )
        loops = kernel_set(kernels)
        self.layout = PropagationLayout(
            geometry,
            pupil,
            wavelengths_nm,
            modulation_lambda_over_d,
            n_points,
            backend.complex_dtype,
            point_subsets=point_subsets,
            pupil_offset_px=pupil_offset_px,
        )
        self.geometry = geometry
        self.backend = backend
        self.method = method
        self.kernels = kernels
        self.chunk_bytes = int(chunk_bytes)
        self.propagation: Propagation = METHODS[method](
            self.layout, backend, loops, self.chunk_bytes
        )
        lay = self.layout  # its numbers, under the names users of the propagator know
        self.wavelengths_nm, self.n_bands = lay.wavelengths_nm, lay.n_bands
        self.modulation_lambda_over_d = lay.modulation_lambda_over_d
        self.n_points_on_circle, self.n_points = lay.n_points_on_circle, lay.n_points
        self.point_subsets, self.pupil_offset_px = lay.point_subsets, lay.pupil_offset_px
        self.points_px, self.band_of_point = lay.points_px, lay.band_of_point
        self.fft_size = lay.fft_size

    # ---------------------------------------- used by ``soapy_pwfs bench``
    def _items_per_chunk(self, n_items: int) -> int:
        return items_per_chunk(n_items, self.fft_size, self.backend.complex_dtype, self.chunk_bytes)

    def _separable_schedule(self, n_opd: int) -> list:
        return self.propagation.schedule(n_opd)

    def _workers(self) -> list[FFTBackend]:
        return self.propagation.workers()

    # ------------------------------------------------------------ propagation
    def _fields_per_batch(self) -> int:
        item_bytes = self.fft_size**2 * np.dtype(self.backend.complex_dtype).itemsize
        return max(
            self.n_bands, (8 * self.chunk_bytes // item_bytes) // self.n_bands * self.n_bands
        )

    def intensities(self, opd_nm: np.ndarray, binned: bool = True) -> np.ndarray:
        """Noiseless pupil images for a stack of OPDs.

        Parameters
        ----------
        opd_nm : numpy.ndarray
            (n_phase, n_phase) or (N, n_phase, n_phase) optical path difference, nm.
        binned : bool
            Bin to detector pixels (default) or return the phase-grid images.

        Returns
        -------
        numpy.ndarray
            (N, band, y, x) images, each band normalised so that the whole frame sums
            to 1 (the light entering the pupil; multiply by photons to get counts).
        """
        opd = np.asarray(opd_nm, dtype=float)
        if opd.ndim == 2:
            opd = opd[None]
        n = self.geometry.n_phase
        if opd.shape[-2:] != (n, n):
            raise ParameterError(
                "opd_nm", f"must be sampled on the {n} x {n} phase grid (got {opd.shape[-2:]})"
            )
        bin_factor = self.geometry.oversampling if binned else 1
        out_side = self.fft_size // bin_factor
        result = np.empty((len(opd), self.n_bands, out_side, out_side), dtype=float)
        per_batch = max(1, self._fields_per_batch() // self.n_bands)
        norm = self.layout.norm[None, :, None, None]
        for start in range(0, len(opd), per_batch):
            stop = min(start + per_batch, len(opd))
            images = self.propagation.propagate(opd[start:stop], bin_factor)
            images = images.reshape(stop - start, self.n_bands, *images.shape[-2:])
            if not self.propagation.binned_while_accumulating:
                images = bin_image(images, bin_factor)
            result[start:stop] = images * norm
        return result

    def point_intensities(self, opd_nm: np.ndarray, binned: bool = True) -> np.ndarray:
        """Noiseless pupil images of every modulation point, not averaged over the cycle.

        What a detector sees while the modulated PSF sits at one point: the frame
        model of a non-linear detector (the MKID dead time) needs the rate of each
        pixel point by point, not its cycle mean.

        Parameters
        ----------
        opd_nm : numpy.ndarray
            (n_phase, n_phase) or (N, n_phase, n_phase) optical path difference, nm.
        binned : bool
            Bin to detector pixels (default) or return the phase-grid images.

        Returns
        -------
        numpy.ndarray
            (N, point, y, x) images, points of band 0 first, then band 1, ...
            (``band_of_point``; ``points_px`` gives their positions), each point's
            image summing to 1 like a band image: the mean over a band's points is
            that band's image of :meth:`intensities`.
        """
        opd = self._check_opd(opd_nm)
        bin_factor = self.geometry.oversampling if binned else 1
        out_side = self.fft_size // bin_factor
        n_points = len(self.points_px)
        result = np.empty((len(opd), n_points, out_side, out_side), dtype=float)
        norm = (self.layout.norm * self.layout.n_points)[self.band_of_point][None, :, None, None]
        per_batch = max(1, self._fields_per_batch() // self.n_bands)
        for start in range(0, len(opd), per_batch):
            stop = min(start + per_batch, len(opd))
            images = self.propagation.propagate(opd[start:stop], bin_factor, per_point=True)
            images = images.reshape(stop - start, n_points, *images.shape[-2:])
            if not self.propagation.binned_while_accumulating:
                images = bin_image(images, bin_factor)
            result[start:stop] = images * norm
        return result

    def _check_opd(self, opd_nm: np.ndarray) -> np.ndarray:
        opd = np.asarray(opd_nm, dtype=float)
        if opd.ndim == 2:
            opd = opd[None]
        n = self.geometry.n_phase
        if opd.shape[-2:] != (n, n):
            raise ParameterError(
                "opd_nm", f"must be sampled on the {n} x {n} phase grid (got {opd.shape[-2:]})"
            )
        return opd

    def focal_intensity(self, opd_nm: np.ndarray, band: int = 0) -> np.ndarray:
        """Modulated PSF at the pyramid tip for one band, centred, normalised to sum 1."""
        return self.layout.modulated_psf(opd_nm, band)


class Pyramid:
    """Monochromatic modulated pyramid wavefront sensor.

    Parameters
    ----------
    wavelength_nm : float
        Sensing wavelength, nm.
    diameter_m : float
        Telescope diameter, m.
    modulation_arcsec : float
        Radius of the circular modulation on sky, arcsec (0 for none).
    geometry : PyramidGeometry
        Sampling (see :func:`~soapy_pwfs.optics.geometry.make_geometry`).
    pupil : numpy.ndarray, optional
        (n_phase, n_phase) pupil amplitude; default a clear circular pupil, or an annulus
        with ``central_obstruction``.
    central_obstruction : float
        Used only when ``pupil`` is not given.
    n_modulation_points : int, optional
        Default :func:`default_modulation_points` (<= 1 lambda/D spacing on the circle).
    backend : FFTBackend, optional
        Shared FFT plans; default single precision with pyfftw.
    method : {"separable", "shifted_mask", "direct"}
        Fast models (identical results) or the reference tilted-pupil model.
    kernels : {"numba", "numpy"}
        Implementation of the inner loops.
    """

    def __init__(
        self,
        wavelength_nm: float,
        diameter_m: float,
        modulation_arcsec: float,
        geometry: PyramidGeometry,
        pupil: np.ndarray | None = None,
        central_obstruction: float = 0.0,
        n_modulation_points: int | None = None,
        backend: FFTBackend | None = None,
        method: Method = "separable",
        kernels: str = "numba",
        chunk_bytes: int = DEFAULT_CHUNK_BYTES,
    ) -> None:
        if not wavelength_nm > 0:
            raise ParameterError("wavelength_nm", f"must be > 0 (got {wavelength_nm})")
        (band,) = band_modulations(
            [wavelength_nm], diameter_m, modulation_arcsec, geometry, n_modulation_points
        )
        self.wavelength_nm = float(wavelength_nm)
        self.diameter_m = float(diameter_m)
        self.modulation_arcsec = float(modulation_arcsec)
        self.geometry = geometry
        self.modulation_lambda_over_d = band.modulation_lambda_over_d
        self.n_modulation_points = band.n_modulation_points
        if pupil is None:
            pupil = circular_pupil(geometry.n_phase, central_obstruction)
        self.pupil = np.asarray(pupil, dtype=float)
        self.backend = backend if backend is not None else FFTBackend()
        self.propagator = PyramidPropagator(
            geometry,
            self.pupil,
            [self.wavelength_nm],
            [self.modulation_lambda_over_d],
            [self.n_modulation_points],
            self.backend,
            method=method,
            kernels=kernels,
            chunk_bytes=chunk_bytes,
        )

    def intensity(self, opd_nm: np.ndarray) -> np.ndarray:
        """Noiseless detector image (y, x) for one OPD (nm), summing to 1."""
        return self.propagator.intensities(opd_nm)[0, 0]

    def intensities(self, opd_nm: np.ndarray) -> np.ndarray:
        """Noiseless detector images (N, y, x) for a stack of OPDs (nm)."""
        return self.propagator.intensities(opd_nm)[:, 0]

    def focal_intensity(self, opd_nm: np.ndarray) -> np.ndarray:
        """Modulated PSF at the pyramid tip (centred), for figures."""
        return self.propagator.focal_intensity(opd_nm)
