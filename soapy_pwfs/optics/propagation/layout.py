"""What every propagation method shares: grids, pupil placement, points and masks.

One :class:`PropagationLayout` is built per propagator and handed to its method; the
methods differ only in how they run the FFTs, never in what they compute.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from soapy_pwfs.errors import ParameterError
from soapy_pwfs.optics.geometry import PyramidGeometry
from soapy_pwfs.optics.kernels import KernelSet


def signed_half_frequencies(n: int) -> np.ndarray:
    """Focal coordinates (samples) in FFT order, offset by half a sample."""
    return np.fft.fftfreq(n, d=1.0 / n) + 0.5


def check_point_subsets(
    point_subsets: Sequence[Sequence[int]] | None, n_points: np.ndarray
) -> list[np.ndarray]:
    """Indices of the propagated points of each band (all points by default)."""
    if point_subsets is None:
        return [np.arange(int(count)) for count in n_points]
    if len(point_subsets) != len(n_points):
        raise ParameterError(
            "point_subsets",
            f"needs one index list per band ({len(n_points)}), got {len(point_subsets)}",
        )
    subsets = []
    for band, (subset, count) in enumerate(zip(point_subsets, n_points, strict=True)):
        idx = np.asarray(subset, dtype=int)
        if idx.ndim != 1 or idx.size == 0 or idx.min() < 0 or idx.max() >= count:
            raise ParameterError(
                "point_subsets",
                f"band {band} needs a non-empty list of point indices in [0, {count}) "
                f"(got {np.asarray(subset).tolist()})",
            )
        if np.unique(idx).size != idx.size:
            raise ParameterError("point_subsets", f"band {band} lists a point twice")
        subsets.append(idx)
    return subsets


class PropagationLayout:
    """Sampling, pupil, bands and modulation points of one batched propagation.

    Parameters
    ----------
    geometry : PyramidGeometry
        Grid sizes, padding, pupil placement and focal sampling.
    pupil : numpy.ndarray
        (n_phase, n_phase) pupil amplitude (its edge model is already in the values).
    wavelengths_nm : sequence of float
        Band wavelengths, nm.
    modulation_lambda_over_d : sequence of float
        Modulation radius of each band, lambda/D at that band.
    n_points : sequence of int
        Points on the modulation circle of each band.
    complex_dtype : numpy.dtype
        Precision of the stored pupil and mask factors.
    point_subsets : sequence of sequence of int, optional
        Per band, the indices of the points to propagate (default all).
    pupil_offset_px : sequence of float, optional
        Chromatic pupil offset of each band, detector px (a per-band face tilt).

    Attributes
    ----------
    points_px : numpy.ndarray
        (points, 2) modulation offsets (y, x) of every propagated point of every band,
        focal samples, bands one after the other.
    band_of_point : numpy.ndarray
        Band of each row of ``points_px``.
    first_point : numpy.ndarray
        (n_bands + 1,) first row of each band in ``points_px``.
    norm : numpy.ndarray
        Per band, the factor that makes the sum over points of ``|pupil field|^2``
        (FFTs unnormalised) a frame summing to 1.
    """

    def __init__(
        self,
        geometry: PyramidGeometry,
        pupil: np.ndarray,
        wavelengths_nm: Sequence[float],
        modulation_lambda_over_d: Sequence[float],
        n_points: Sequence[int],
        complex_dtype: np.dtype,
        point_subsets: Sequence[Sequence[int]] | None = None,
        pupil_offset_px: Sequence[float] | None = None,
    ) -> None:
        n = geometry.n_phase
        if pupil.shape != (n, n):
            raise ParameterError(
                "pupil", f"must be ({n}, {n}) to match the phase sampling (got {pupil.shape})"
            )
        self.geometry = geometry
        self.complex_dtype = complex_dtype
        self.wavelengths_nm = np.asarray(wavelengths_nm, dtype=float)
        self.n_bands = len(self.wavelengths_nm)
        self.modulation_lambda_over_d = np.asarray(modulation_lambda_over_d, dtype=float)
        self.n_points_on_circle = np.asarray(n_points, dtype=int)
        self.point_subsets = check_point_subsets(point_subsets, self.n_points_on_circle)
        self.n_points = np.array([len(s) for s in self.point_subsets], dtype=int)

        size = self.fft_size
        start = geometry.input_start_px
        self.pupil_slice = (slice(start, start + n), slice(start, start + n))
        grid = np.arange(size, dtype=float)
        # The half-sample offset of the focal samples is a tilt of half a focal pixel.
        ramp = np.exp(-1j * np.pi * (grid[:, None] + grid[None, :]) / size)
        self.pupil_amplitude = pupil.astype(float)
        self.pupil_ramp = (pupil * ramp[self.pupil_slice]).astype(complex_dtype)
        self.phase_per_nm = 2.0 * np.pi / self.wavelengths_nm
        self._make_points()
        self.pupil_offset_px = self._check_offsets(pupil_offset_px)
        # |IFFT(FFT(E) mask)|^2 summed over the grid is size^4 sum|E|^2 per point.
        energy = float(np.sum(self.pupil_amplitude**2))
        self.norm = 1.0 / (self.n_points * size**4 * energy)

    @property
    def fft_size(self) -> int:
        """FFT grid side, samples."""
        return self.geometry.fft_size

    def _make_points(self) -> None:
        """Modulation points of every band, in focal samples (y, x), concatenated."""
        px_per_lod = self.geometry.focal_px_per_lambda_over_d
        points, band_of_point = [], []
        for band, (radius, count) in enumerate(
            zip(self.modulation_lambda_over_d, self.n_points_on_circle, strict=True)
        ):
            angles = 2.0 * np.pi * self.point_subsets[band] / count
            r_px = radius * px_per_lod
            points.append(np.stack([r_px * np.sin(angles), r_px * np.cos(angles)], axis=1))
            band_of_point.append(np.full(len(angles), band))
        self.points_px = np.concatenate(points)
        self.band_of_point = np.concatenate(band_of_point)
        self.first_point = np.concatenate([[0], np.cumsum(self.n_points)])

    def _check_offsets(self, pupil_offset_px: Sequence[float] | None) -> np.ndarray | None:
        if pupil_offset_px is None:
            return None
        offsets = np.asarray(pupil_offset_px, dtype=float)
        if offsets.shape != (self.n_bands,) or not np.all(np.isfinite(offsets)):
            raise ParameterError(
                "pupil_offset_px",
                f"needs one finite offset per band ({self.n_bands}), got {offsets.tolist()}",
            )
        return offsets

    def face_shift_px(self) -> int | np.ndarray:
        """Distance of each pupil image from the axis, phase px: one number, or a
        (points, 1) column when dispersion moves the pupils of each band."""
        shift = self.geometry.pupil_shift_phase_px
        if self.pupil_offset_px is None:
            return shift
        # A face tilt of s phase px puts its pupil s px off axis: dispersion makes
        # the tilt, hence the pupil position, depend on the band (sub-pixel allowed).
        offsets = self.geometry.oversampling * self.pupil_offset_px[self.band_of_point]
        return (shift + offsets)[:, None]

    def face_masks(self, shifted: bool) -> tuple[np.ndarray, np.ndarray]:
        """Separable pyramid mask of every point, ``(mask_y, mask_x)``, each (points, size).

        ``shifted``: the mask moved by each modulation point (the shifted-mask models);
        otherwise the mask stays put for every point (the tilted-pupil model).
        """
        size = self.fft_size
        v = signed_half_frequencies(size)
        shift = self.face_shift_px()
        if shifted:
            vy = v[None, :] + self.points_px[:, 0:1]
            vx = v[None, :] + self.points_px[:, 1:2]
        else:
            vy = np.broadcast_to(v, (len(self.points_px), size))
            vx = vy
        cdt = self.complex_dtype
        mask_y = np.exp(-2j * np.pi * shift * np.abs(vy) / size).astype(cdt)
        mask_x = np.exp(-2j * np.pi * shift * np.abs(vx) / size).astype(cdt)
        return mask_y, mask_x

    def pupil_tilts(self) -> np.ndarray:
        """(points, n_phase, n_phase) pupil tilts that move the PSF to each point."""
        size = self.fft_size
        grid = np.arange(size, dtype=float)
        tilt = (
            2.0
            * np.pi
            * (
                self.points_px[:, 0, None, None] * grid[None, :, None]
                + self.points_px[:, 1, None, None] * grid[None, None, :]
            )
            / size
        )
        return np.exp(1j * tilt[(slice(None), *self.pupil_slice)]).astype(self.complex_dtype)

    def write_field(
        self, kernels: KernelSet, out: np.ndarray, screen: np.ndarray, band: int
    ) -> None:
        """Write the pupil field of ``screen`` (OPD, nm) at ``band`` into the FFT grid
        ``out``, leaving the padding untouched."""
        start = self.geometry.input_start_px
        kernels.write_pupil_field(
            out, start, start, self.pupil_ramp, screen, float(self.phase_per_nm[band])
        )

    def modulated_psf(self, opd_nm: np.ndarray, band: int = 0) -> np.ndarray:
        """Modulated PSF at the pyramid tip for one band, centred, normalised to sum 1
        (for figures: the shifts are Fourier interpolations of the PSF)."""
        size = self.fft_size
        rows, cols = self.pupil_slice
        field = np.zeros((size, size), dtype=complex)
        field[rows, cols] = self.pupil_ramp * np.exp(
            1j * np.asarray(opd_nm) * self.phase_per_nm[band]
        )
        psf = np.abs(np.fft.fft2(field)) ** 2
        total = np.zeros_like(psf)
        freq = np.fft.fftfreq(size, d=1.0 / size)
        for p in range(self.first_point[band], self.first_point[band + 1]):
            dy, dx = self.points_px[p]
            # Sub-sample shifts by Fourier interpolation of the PSF (illustration only).
            total += np.abs(
                np.fft.ifft2(
                    np.fft.fft2(psf)
                    * np.exp(-2j * np.pi * (dy * freq[:, None] + dx * freq[None, :]) / size)
                )
            )
        total /= total.sum()
        return np.fft.fftshift(total)
