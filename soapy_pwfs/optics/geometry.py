"""Sampling of the pyramid sensor: phase grid, FFT grid, detector and focal field.

The geometry is the same for every wavelength band (docs/design.md, section 4): the pupil images
are placed by the number of phase pixels across the pupil and the pupil separation
only, so one :class:`PyramidGeometry` is shared by all monochromatic pyramids of a
polychromatic sensor.

Worked example (the paper): 40 detector pixels across each pupil image, a 4 pixel gap,
2 phase pixels per detector pixel -> 80 phase pixels, an FFT grid of 176 px, a detector
of 88 x 88 px, a focal sampling of 2.2 px per lambda/D and a focal field of 80 lambda/D.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from soapy_pwfs.errors import ParameterError

#: Largest prime factor accepted in an FFT size (FFTW has fast codelets up to 13; the
#: paper's 176 = 16 x 11 grid is as fast per point as its power-of-two neighbours).
FFT_MAX_PRIME = 11


def _largest_prime_factor(n: int) -> int:
    largest, p = 1, 2
    while p * p <= n:
        while n % p == 0:
            largest, n = p, n // p
        p += 1
    return max(largest, n) if n > 1 else largest


@dataclass(frozen=True)
class PyramidGeometry:
    """Sampling shared by every band of a pyramid sensor.

    Attributes
    ----------
    detector_pupil_px : int
        Detector pixels across one pupil image.
    oversampling : int
        Phase pixels per detector pixel (the phase grid is an integer multiple of the
        detector sampling, so binning needs no interpolation).
    pupil_separation_px : int
        Gap between the edges of adjacent pupil images, detector pixels.
    detector_size_px : int
        Detector frame side, pixels (two pupils, the gap, half a gap at each edge).
    """

    detector_pupil_px: int
    oversampling: int
    pupil_separation_px: int
    detector_size_px: int

    @property
    def n_phase(self) -> int:
        """Phase pixels across the pupil."""
        return self.detector_pupil_px * self.oversampling

    @property
    def fft_size(self) -> int:
        """Side of the FFT grid in phase pixels (the output plane has the input sampling)."""
        return self.detector_size_px * self.oversampling

    @property
    def pupil_shift_phase_px(self) -> int:
        """Distance from the optical axis to each pupil image centre along x and y, phase px."""
        return self.oversampling * (self.detector_pupil_px + self.pupil_separation_px) // 2

    @property
    def input_start_px(self) -> int:
        """First row/column of the pupil in the FFT input grid, phase px."""
        return self.oversampling * (self.detector_size_px - self.detector_pupil_px) // 2

    @property
    def focal_px_per_lambda_over_d(self) -> float:
        """Focal-plane samples per lambda/D, identical for every wavelength."""
        return self.fft_size / self.n_phase

    @property
    def field_of_view_lambda_over_d(self) -> float:
        """Full width of the focal field at the pyramid tip, lambda/D (= n_phase)."""
        return float(self.n_phase)

    def detector_start(self, sign: int) -> int:
        """First detector row/column of the pupil images displaced by ``sign`` (+1 or -1)."""
        start = self.input_start_px + sign * self.pupil_shift_phase_px
        return start // self.oversampling

    def max_modulation_lambda_over_d(self, margin_lambda_over_d: float) -> float:
        """Largest modulation radius whose circle plus margin stays inside the focal field."""
        return self.field_of_view_lambda_over_d / 2.0 - margin_lambda_over_d


def make_geometry(
    detector_pupil_px: int,
    oversampling: int,
    pupil_separation_px: int,
    detector_size_px: int | None = None,
    focal_sampling: float | None = None,
) -> PyramidGeometry:
    """Choose and check the sampling of a pyramid sensor.

    Parameters
    ----------
    detector_pupil_px : int
        Detector pixels across each pupil image (the paper: 40).
    oversampling : int
        Phase pixels per detector pixel (>= 1).
    pupil_separation_px : int
        Edge-to-edge gap between pupil images, detector pixels (>= 0).
    detector_size_px : int, optional
        Detector side in pixels. Default: the smallest side that holds two pupils, the
        gap between them and half a gap outside each, keeps the layout symmetric and
        gives an FFT size with no prime factor above 11.
    focal_sampling : float, optional
        Smallest acceptable focal-plane sampling, samples per lambda/D (the FFT grid is
        padded beyond the geometric minimum until it is reached; the pupil images do not
        move, the detector frame only grows by dark margin). Default: the geometric
        minimum, ``2 (detector_pupil_px + pupil_separation_px) / detector_pupil_px``
        (2.2 for the paper). Ignored when ``detector_size_px`` is given.

    Returns
    -------
    PyramidGeometry

    Raises
    ------
    ParameterError
        Naming the parameter when the sampling is inconsistent.
    """
    for name, value, minimum in (
        ("detector_pupil_px", detector_pupil_px, 2),
        ("oversampling", oversampling, 1),
        ("pupil_separation_px", pupil_separation_px, 0),
    ):
        if not isinstance(value, (int, np.integer)) or value < minimum:
            raise ParameterError(name, f"must be an integer >= {minimum} (got {value!r})")
    if (detector_pupil_px + pupil_separation_px) % 2:
        raise ParameterError(
            "pupil_separation_px",
            f"detector_pupil_px + pupil_separation_px must be even so the four pupils sit "
            f"symmetrically on whole pixels (got {detector_pupil_px} + {pupil_separation_px});"
            f" use {pupil_separation_px + 1}",
        )
    # Half a gap outside each outer pupil edge: on the periodic FFT grid the pupils are
    # then equally spaced (the wrap-around gap equals the inner one) and light
    # diffracted just outside a pupil does not fold onto the opposite one.
    minimum_side = 2 * (detector_pupil_px + pupil_separation_px)
    if focal_sampling is not None:
        if not focal_sampling > 0:
            raise ParameterError("focal_sampling", f"must be > 0 (got {focal_sampling!r})")
    if detector_size_px is None:
        side = minimum_side
        if focal_sampling is not None:
            # focal samples per lambda/D = fft_size / n_phase = side / detector_pupil_px
            side = max(side, math.ceil(focal_sampling * detector_pupil_px - 1e-9))
        while (
            _largest_prime_factor(side * oversampling) > FFT_MAX_PRIME
            or (side - detector_pupil_px) % 2
        ):
            side += 1
        detector_size_px = side
    if detector_size_px < minimum_side:
        raise ParameterError(
            "detector_size_px",
            f"must be >= 2*(detector_pupil_px + pupil_separation_px) = {minimum_side} "
            f"(got {detector_size_px})",
        )
    if (detector_size_px - detector_pupil_px) % 2:
        raise ParameterError(
            "detector_size_px",
            "detector_size_px - detector_pupil_px must be even to centre the pupils",
        )
    return PyramidGeometry(
        int(detector_pupil_px), int(oversampling), int(pupil_separation_px), int(detector_size_px)
    )


#: Pupil edge models: ``binary`` samples the annulus at pixel centres; ``grey`` gives
#: each pixel the fraction of its area inside the annulus (the amplitude of the field
#: averaged over the pixel), which removes the staircase edge of a coarse grid.
PUPIL_EDGES = ("binary", "grey")


def circular_pupil(
    n_pixels: int,
    central_obstruction: float = 0.0,
    edge: str = "binary",
    subsamples: int = 16,
) -> np.ndarray:
    """Annular pupil, symmetric about the array centre.

    Parameters
    ----------
    n_pixels : int
        Pixels across the pupil diameter.
    central_obstruction : float
        Obstruction diameter as a fraction of the pupil diameter, in [0, 1).
    edge : {"binary", "grey"}
        ``binary``: 1 where the pixel centre is inside the annulus (the default);
        ``grey``: the area fraction of each pixel inside it, estimated on
        ``subsamples`` x ``subsamples`` points per pixel.
    subsamples : int
        Sub-pixel samples per axis for the grey edge.

    Returns
    -------
    numpy.ndarray
        (n_pixels, n_pixels) float64 array in [0, 1] (0 and 1 only for ``binary``).
    """
    if not 0.0 <= central_obstruction < 1.0:
        raise ParameterError(
            "central_obstruction", f"must be in [0, 1) (got {central_obstruction})"
        )
    if edge not in PUPIL_EDGES:
        raise ParameterError("pupil_edge", f"must be one of {PUPIL_EDGES} (got {edge!r})")
    coords = np.arange(n_pixels) + 0.5 - n_pixels / 2.0
    radius = np.hypot(coords[:, None], coords[None, :]) / (n_pixels / 2.0)
    binary = ((radius <= 1.0) & (radius >= central_obstruction)).astype(np.float64)
    if edge == "binary":
        return binary
    if not isinstance(subsamples, (int, np.integer)) or subsamples < 2:
        raise ParameterError("subsamples", f"must be an integer >= 2 (got {subsamples!r})")
    # Only pixels the edge can cross need sub-sampling (a pixel spans < 0.75 px radius).
    half_diag = 0.75 / (n_pixels / 2.0)
    edge_px = (np.abs(radius - 1.0) < half_diag) | (
        np.abs(radius - central_obstruction) < half_diag
    )
    rows, cols = np.nonzero(edge_px)
    offsets = (np.arange(subsamples) + 0.5) / subsamples - 0.5
    sy = coords[rows, None, None] + offsets[None, :, None]
    sx = coords[cols, None, None] + offsets[None, None, :]
    r = np.hypot(sy, sx) / (n_pixels / 2.0)
    inside = (r <= 1.0) & (r >= central_obstruction)
    grey = binary.copy()
    grey[rows, cols] = inside.mean(axis=(1, 2))
    return grey


def bin_image(image: np.ndarray, factor: int) -> np.ndarray:
    """Sum ``factor`` x ``factor`` blocks of the last two axes (photon-conserving)."""
    if factor == 1:
        return image
    *lead, ny, nx = image.shape
    return image.reshape(*lead, ny // factor, factor, nx // factor, factor).sum(axis=(-3, -1))


def lambda_over_d_rad(wavelength_nm: float, diameter_m: float) -> float:
    """Diffraction angle lambda/D in radians."""
    return wavelength_nm * 1e-9 / diameter_m


ARCSEC_RAD = math.pi / (180.0 * 3600.0)
