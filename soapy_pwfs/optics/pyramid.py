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
points go through one batched plan (DESIGN section 4). ``method="direct"`` keeps the
paper's literal tilt-the-pupil model as a reference.

``method="separable"`` (the default) computes exactly the same thing faster. The mask
is separable, ``M(v) = M_y(v_y) M_x(v_x)``, so the inverse 2-D FFT of ``F M`` is a row
transform of ``F M_x`` followed by a column transform after multiplying row ``y`` by
``M_y(v_y)``. Points at angles ``theta`` and ``-theta`` have the same ``m_x``: they share
the row stage, which removes about a quarter of the FFT work.

Conventions. Focal samples are taken at half-integer frequencies, so the pyramid apex
falls between four pixels and no sample sits on an edge of the mask. The face seen by
focal coordinates with ``v_x > 0, v_y > 0`` images its pupil at ``(+s, +s)`` from the
detector centre, where ``s`` is :attr:`PyramidGeometry.pupil_shift_phase_px`. A positive
OPD gradient along +x moves the PSF towards +v_x.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Literal

import numpy as np

from soapy_pwfs.errors import ParameterError
from soapy_pwfs.optics.fft import FFTBackend
from soapy_pwfs.optics.geometry import (
    ARCSEC_RAD,
    PyramidGeometry,
    bin_image,
    circular_pupil,
    lambda_over_d_rad,
)
from soapy_pwfs.optics.kernels import KERNELS, write_pupil_field

Method = Literal["shifted_mask", "separable", "direct"]

#: Focal-field margin kept free outside the modulation circle, lambda/D: the PSF core
#: and its first rings must stay on the pyramid for every modulation point.
FIELD_MARGIN_LAMBDA_OVER_D = 3.0

#: Default bytes of FFT buffer per batched inverse transform (a few FFTs that stay in
#: the last-level cache while they are filled, transformed and accumulated).
DEFAULT_CHUNK_BYTES = 2**20


_POOLS: dict = {}


def _shared_pool(n_workers: int):
    """One thread pool per worker count for the whole process (threads idle cheaply;
    a pool per sensor would leave threads behind in long sweeps)."""
    pool = _POOLS.get(n_workers)
    if pool is None:
        from concurrent.futures import ThreadPoolExecutor

        pool = _POOLS[n_workers] = ThreadPoolExecutor(
            max_workers=n_workers, thread_name_prefix="soapy_pwfs-fft"
        )
    return pool


def default_modulation_points(
    radius_lambda_over_d: float, spacing_lambda_over_d: float = 1.0
) -> int:
    """Number of modulation points: spacing <= ``spacing_lambda_over_d`` along the circle.

    A multiple of 4 keeps the four pyramid faces equally sampled; no modulation gives
    a single point. The default spacing, 1 lambda/D, is the peers' rule; see
    docs/convergence.md for what finer spacings change.
    """
    if radius_lambda_over_d <= 0.0:
        return 1
    if not spacing_lambda_over_d > 0:
        raise ParameterError(
            "spacing_lambda_over_d", f"must be > 0 (got {spacing_lambda_over_d!r})"
        )
    path = 2.0 * math.pi * radius_lambda_over_d / spacing_lambda_over_d
    return 4 * max(1, math.ceil(path / 4.0 - 1e-9))


def modulation_radius_lambda_over_d(
    modulation_arcsec: float, wavelength_nm: float, diameter_m: float
) -> float:
    """Modulation radius in lambda/D at ``wavelength_nm`` for an angle fixed on sky."""
    return modulation_arcsec * ARCSEC_RAD / lambda_over_d_rad(wavelength_nm, diameter_m)


def _check_point_subsets(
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


def _signed_half_frequencies(n: int) -> np.ndarray:
    """Focal coordinates (samples) in FFT order, offset by half a sample."""
    return np.fft.fftfreq(n, d=1.0 / n) + 0.5


class PyramidPropagator:
    """Batched noiseless propagation of several bands through one pyramid.

    This is the engine behind :class:`Pyramid` and
    :class:`~soapy_pwfs.optics.polychromatic.PolychromaticPyramid`; it is public for
    users who need the raw machinery.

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
        Implementation of the fill/accumulate loops.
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
        n = geometry.n_phase
        if pupil.shape != (n, n):
            raise ParameterError(
                "pupil", f"must be ({n}, {n}) to match the phase sampling (got {pupil.shape})"
            )
        if method not in ("shifted_mask", "separable", "direct"):
            raise ParameterError(
                "method",
                f"must be 'separable', 'shifted_mask' or 'direct' (got {method!r})",
            )
        if kernels not in KERNELS:
            raise ParameterError("kernels", f"must be one of {sorted(KERNELS)} (got {kernels!r})")
        self.geometry = geometry
        self.backend = backend
        self.method = method
        self.wavelengths_nm = np.asarray(wavelengths_nm, dtype=float)
        self.n_bands = len(self.wavelengths_nm)
        self.modulation_lambda_over_d = np.asarray(modulation_lambda_over_d, dtype=float)
        self.n_points_on_circle = np.asarray(n_points, dtype=int)
        self.point_subsets = _check_point_subsets(point_subsets, self.n_points_on_circle)
        self.n_points = np.array([len(s) for s in self.point_subsets], dtype=int)
        self._fill, self._accumulate = KERNELS[kernels]
        self.chunk_bytes = int(chunk_bytes)

        size = geometry.fft_size
        cdt = backend.complex_dtype
        start = geometry.input_start_px
        self._pupil_slice = (slice(start, start + n), slice(start, start + n))
        grid = np.arange(size, dtype=float)
        # The half-sample offset of the focal samples is a tilt of half a focal pixel.
        ramp = np.exp(-1j * np.pi * (grid[:, None] + grid[None, :]) / size)
        self._pupil_amplitude = pupil.astype(float)
        self._pupil_ramp = (pupil * ramp[self._pupil_slice]).astype(cdt)
        self._phase_per_nm = 2.0 * np.pi / self.wavelengths_nm

        # Modulation points of every band, in focal samples (y, x), concatenated.
        px_per_lod = geometry.focal_px_per_lambda_over_d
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
        self._first_point = np.concatenate([[0], np.cumsum(self.n_points)])

        v = _signed_half_frequencies(size)
        shift = geometry.pupil_shift_phase_px
        self.pupil_offset_px = None
        if pupil_offset_px is not None:
            offsets = np.asarray(pupil_offset_px, dtype=float)
            if offsets.shape != (self.n_bands,) or not np.all(np.isfinite(offsets)):
                raise ParameterError(
                    "pupil_offset_px",
                    f"needs one finite offset per band ({self.n_bands}), got {offsets.tolist()}",
                )
            self.pupil_offset_px = offsets
            # A face tilt of s phase px puts its pupil s px off axis: dispersion makes
            # the tilt, hence the pupil position, depend on the band (sub-pixel allowed).
            shift = (shift + geometry.oversampling * offsets[self.band_of_point])[:, None]
        if method in ("shifted_mask", "separable"):
            vy = v[None, :] + self.points_px[:, 0:1]
            vx = v[None, :] + self.points_px[:, 1:2]
        else:  # the pupil is tilted instead; the mask stays put
            vy = np.broadcast_to(v, (len(self.points_px), size))
            vx = vy
        self._mask_y = np.exp(-2j * np.pi * shift * np.abs(vy) / size).astype(cdt)
        self._mask_x = np.exp(-2j * np.pi * shift * np.abs(vx) / size).astype(cdt)
        if method == "direct":
            tilt = (
                2.0
                * np.pi
                * (
                    self.points_px[:, 0, None, None] * grid[None, :, None]
                    + self.points_px[:, 1, None, None] * grid[None, None, :]
                )
                / size
            )
            self._tilts = np.exp(1j * tilt[(slice(None), *self._pupil_slice)]).astype(cdt)

        if method == "separable":
            self._make_row_groups()
        self._schedules: dict[int, list] = {}
        self._worker_backends: list[FFTBackend] | None = None
        self._pool = None
        self._forward_plans: dict[int, tuple] = {}

        # |IFFT(FFT(E) mask)|^2 summed over the grid is size^4 sum|E|^2 per point.
        energy = float(np.sum(self._pupil_amplitude**2))
        self._norm = 1.0 / (self.n_points * size**4 * energy)

    def _make_row_groups(self) -> None:
        """Group the points of each band that share m_x (they share the row stage)."""
        index: dict[tuple[int, float], int] = {}
        group_of_point = np.empty(len(self.points_px), dtype=np.int64)
        first = []
        for p, (band, mx) in enumerate(zip(self.band_of_point, self.points_px[:, 1], strict=True)):
            key = (int(band), round(float(mx), 9))
            if key not in index:
                index[key] = len(index)
                first.append(p)
            group_of_point[p] = index[key]
        self._group_of_point = group_of_point
        self._group_band = self.band_of_point[first]
        self._group_mask_x = np.ascontiguousarray(self._mask_x[first])
        self._group_points = [np.flatnonzero(group_of_point == g) for g in range(len(first))]
        # The last point of a group has its row factor applied before the row FFT
        # (a constant per row commutes with it) and is transformed in place; the other
        # point of a +-theta pair is a copy scaled by the ratio of the two row factors.
        last = [members[-1] for members in self._group_points]
        self._group_mask_y = np.ascontiguousarray(self._mask_y[last])
        ratio = np.ones_like(self._group_mask_y)
        for g, members in enumerate(self._group_points):
            if len(members) == 2:
                ratio[g] = self._mask_y[members[0]] * np.conj(self._mask_y[members[1]])
        self._group_ratio = ratio

    def _separable_schedule(self, n_opd: int) -> list:
        """Chunks of (row items, pair-copy items) for ``n_opd`` OPDs, cached."""
        cached = self._schedules.get(n_opd)
        if cached is not None:
            return cached
        item_bytes = self.fft_size**2 * np.dtype(self.backend.complex_dtype).itemsize
        max_items = max(2, self.chunk_bytes // item_bytes)
        chunks, rows, pairs = [], [], []

        def close() -> None:
            if rows:
                r = np.array(rows, dtype=np.int64).reshape(-1, 2)
                q = np.array(pairs, dtype=np.int64).reshape(-1, 3)
                chunks.append(
                    tuple(
                        np.ascontiguousarray(a)
                        for a in (r[:, 0], r[:, 1], q[:, 0], q[:, 1], q[:, 2])
                    )
                )
                rows.clear()
                pairs.clear()

        for i in range(n_opd):
            for g, members in enumerate(self._group_points):
                field = i * self.n_bands + int(self._group_band[g])
                if rows and len(rows) + len(pairs) + len(members) > max_items:
                    close()
                if len(members) == 2:
                    pairs.append((len(rows), g, field))
                rows.append((field, g))
        close()
        self._schedules[n_opd] = chunks
        return chunks

    def _write_field(self, out: np.ndarray, screen: np.ndarray, band: int) -> None:
        start = self.geometry.input_start_px
        write_pupil_field(
            out, start, start, self._pupil_ramp, screen, float(self._phase_per_nm[band])
        )

    def _forward_separable(self, opd: np.ndarray) -> np.ndarray:
        """Pupil fields and their forward FFTs, split over the worker threads.

        The separable path runs every FFT single-threaded on its own worker threads:
        FFTW's threads spin after a multi-threaded transform and would steal the cores
        the workers need next (measured: 12.9 vs 7.6 ms per two-band frame).
        """
        n_fields = len(opd) * self.n_bands
        cached = self._forward_plans.get(n_fields)
        workers = self._workers()
        if cached is None:
            fields = workers[0].aligned_zeros((n_fields, self.fft_size, self.fft_size))
            bounds = np.linspace(0, n_fields, min(len(workers), n_fields) + 1).astype(int)
            parts = [
                (lo, hi, w.plan_on_array(fields[lo:hi], forward=True))
                for w, lo, hi in zip(workers, bounds[:-1], bounds[1:], strict=False)
            ]
            cached = self._forward_plans[n_fields] = (fields, parts)
        fields, parts = cached

        def run(lo: int, hi: int, plan) -> None:
            fields[lo:hi] = 0
            for f in range(lo, hi):
                self._write_field(fields[f], opd[f // self.n_bands], f % self.n_bands)
            plan.execute()

        if len(parts) == 1:
            run(*parts[0])
        else:
            for future in [self._pool_executor().submit(run, *part) for part in parts]:
                future.result()
        return fields

    def _pool_executor(self):
        if self._pool is None:
            self._pool = _shared_pool(len(self._workers()))
        return self._pool

    def _workers(self) -> list[FFTBackend]:
        """One single-threaded FFT backend per worker thread (own plans and buffers)."""
        if self._worker_backends is None:
            b = self.backend
            self._worker_backends = [
                FFTBackend(b.precision, 1, b.planner, b.use_pyfftw, b.wisdom)
                for _ in range(b.threads)
            ]
        return self._worker_backends

    def _propagate_separable(
        self, fields: np.ndarray, n_fields: int, bin_factor: int = 1
    ) -> np.ndarray:
        """Row stage shared by +-theta, column stage per point, on worker threads.

        Each worker runs whole chunks with single-threaded FFTW plans: on small
        batches that beats multi-threaded FFTW, and the numba loops (which release
        the GIL) run in parallel too.
        """
        schedule = self._separable_schedule(n_fields // self.n_bands)
        workers = self._workers()
        side = self.fft_size // bin_factor
        shape = (n_fields, side, side)
        if len(workers) == 1 or len(schedule) == 1:
            return self._run_chunks(workers[0], fields, schedule, shape, bin_factor)
        pool = self._pool_executor()
        parts = [schedule[i :: len(workers)] for i in range(len(workers))]
        futures = [
            pool.submit(self._run_chunks, w, fields, part, shape, bin_factor)
            for w, part in zip(workers, parts, strict=True)
            if part
        ]
        results = [f.result() for f in futures]
        total = results[0]
        for other in results[1:]:
            total += other
        return total

    def _run_chunks(
        self,
        backend: FFTBackend,
        fields: np.ndarray,
        chunks: list,
        shape: tuple[int, int, int],
        bin_factor: int,
    ) -> np.ndarray:
        from soapy_pwfs.optics.kernels import (
            accumulate_binned_intensity,
            fill_column_masked,
            fill_masked_fields,
        )

        size = self.fft_size
        intensity = np.zeros(shape, dtype=backend.real_dtype)
        for row_field, row_group, pair_source, pair_group, pair_field in chunks:
            n_rows, n_pairs = len(row_field), len(pair_group)
            row_plan = backend.plan((n_rows, size, size), False, axes=(-1,))
            in_place = backend.plan((n_rows, size, size), False, axes=(-2,), on=row_plan)
            # F * M_x * M_y(last point): the row factor commutes with the row FFT.
            fill_masked_fields(
                fields,
                row_field,
                row_group,
                self._group_mask_x,
                self._group_mask_y,
                row_plan.buffer,
                n_rows,
            )
            row_plan.execute()
            if n_pairs:
                pair_plan = backend.plan((n_pairs, size, size), False, axes=(-2,))
                fill_column_masked(
                    row_plan.buffer,
                    pair_source,
                    pair_group,
                    self._group_ratio,
                    pair_plan.buffer,
                    n_pairs,
                )
                pair_plan.execute()
                accumulate_binned_intensity(
                    pair_plan.buffer, pair_field, n_pairs, intensity, bin_factor
                )
            in_place.execute()
            accumulate_binned_intensity(row_plan.buffer, row_field, n_rows, intensity, bin_factor)
        return intensity

    # ------------------------------------------------------------------ sizes
    @property
    def fft_size(self) -> int:
        """FFT grid side, samples."""
        return self.geometry.fft_size

    def _items_per_chunk(self, n_items: int) -> int:
        item_bytes = self.fft_size**2 * np.dtype(self.backend.complex_dtype).itemsize
        max_items = max(1, self.chunk_bytes // item_bytes)
        n_chunks = math.ceil(n_items / max_items)
        return math.ceil(n_items / n_chunks)

    def _fields_per_batch(self) -> int:
        item_bytes = self.fft_size**2 * np.dtype(self.backend.complex_dtype).itemsize
        return max(
            self.n_bands, (8 * self.chunk_bytes // item_bytes) // self.n_bands * self.n_bands
        )

    # ------------------------------------------------------------ propagation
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
        single = opd.ndim == 2
        if single:
            opd = opd[None]
        n = self.geometry.n_phase
        if opd.shape[-2:] != (n, n):
            raise ParameterError(
                "opd_nm", f"must be sampled on the {n} x {n} phase grid (got {opd.shape[-2:]})"
            )
        size = self.fft_size
        out_side = size // self.geometry.oversampling if binned else size
        result = np.empty((len(opd), self.n_bands, out_side, out_side), dtype=float)
        per_batch = max(1, self._fields_per_batch() // self.n_bands)
        bin_factor = self.geometry.oversampling if binned else 1
        for start in range(0, len(opd), per_batch):
            stop = min(start + per_batch, len(opd))
            images = self._propagate(opd[start:stop], bin_factor)
            images = images.reshape(stop - start, self.n_bands, *images.shape[-2:])
            if images.shape[-1] != out_side:  # methods that accumulate at full resolution
                images = bin_image(images, bin_factor)
            result[start:stop] = images * self._norm[None, :, None, None]
        return result

    def _propagate(self, opd: np.ndarray, bin_factor: int = 1) -> np.ndarray:
        """Sum over modulation points of |pupil field|^2, (N*band, side, side), unscaled.

        The separable path bins by ``bin_factor`` while accumulating; the others
        return full-resolution images.
        """
        n_fields = len(opd) * self.n_bands
        size = self.fft_size
        if self.method == "direct":
            return self._propagate_direct(opd)
        if self.method == "separable":
            fields = self._forward_separable(opd)
            return self._propagate_separable(fields, n_fields, bin_factor)
        forward = self.backend.plan((n_fields, size, size), forward=True)
        fields = forward.buffer
        fields[...] = 0
        for i, screen in enumerate(opd):
            for band in range(self.n_bands):
                self._write_field(fields[i * self.n_bands + band], screen, band)
        forward.execute()

        # Every (field, modulation point) pair is one inverse FFT.
        field_index = np.repeat(
            np.arange(n_fields), self.n_points[np.tile(np.arange(self.n_bands), len(opd))]
        )
        point_index = np.concatenate(
            [
                np.arange(self._first_point[b], self._first_point[b + 1])
                for _ in range(len(opd))
                for b in range(self.n_bands)
            ]
        )
        intensity = np.zeros((n_fields, size, size), dtype=self.backend.real_dtype)
        per_chunk = self._items_per_chunk(len(field_index))
        inverse = self.backend.plan((per_chunk, size, size), forward=False)
        for lo in range(0, len(field_index), per_chunk):
            hi = min(lo + per_chunk, len(field_index))
            f_idx = field_index[lo:hi]
            self._fill(
                fields,
                f_idx,
                point_index[lo:hi],
                self._mask_x,
                self._mask_y,
                inverse.buffer,
                hi - lo,
            )
            inverse.execute()
            self._accumulate(inverse.buffer, f_idx, hi - lo, intensity)
        return intensity

    def _propagate_direct(self, opd: np.ndarray) -> np.ndarray:
        """Reference model: one tilted pupil, one forward and one inverse FFT per point."""
        size = self.fft_size
        rows, cols = self._pupil_slice
        out = np.zeros((len(opd) * self.n_bands, size, size))
        field = np.zeros((size, size), dtype=complex)
        for i, screen in enumerate(opd):
            for band in range(self.n_bands):
                first = self._first_point[band]  # the mask is the same for all of a band's points
                mask = self._mask_y[first][:, None] * self._mask_x[first][None, :]
                base = self._pupil_ramp * np.exp(1j * screen * self._phase_per_nm[band])
                for p in range(self._first_point[band], self._first_point[band + 1]):
                    field[...] = 0
                    field[rows, cols] = base * self._tilts[p]
                    focal = np.fft.fft2(field) * mask
                    pupil_field = np.fft.ifft2(focal) * size**2
                    out[i * self.n_bands + band] += np.abs(pupil_field) ** 2
        return out

    def focal_intensity(self, opd_nm: np.ndarray, band: int = 0) -> np.ndarray:
        """Modulated PSF at the pyramid tip for one band, centred, normalised to sum 1."""
        size = self.fft_size
        rows, cols = self._pupil_slice
        field = np.zeros((size, size), dtype=complex)
        field[rows, cols] = self._pupil_ramp * np.exp(
            1j * np.asarray(opd_nm) * self._phase_per_nm[band]
        )
        psf = np.abs(np.fft.fft2(field)) ** 2
        total = np.zeros_like(psf)
        freq = np.fft.fftfreq(size, d=1.0 / size)
        for p in range(self._first_point[band], self._first_point[band + 1]):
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
        if not diameter_m > 0:
            raise ParameterError("diameter_m", f"must be > 0 (got {diameter_m})")
        if not modulation_arcsec >= 0:
            raise ParameterError("modulation_arcsec", f"must be >= 0 (got {modulation_arcsec})")
        self.wavelength_nm = float(wavelength_nm)
        self.diameter_m = float(diameter_m)
        self.modulation_arcsec = float(modulation_arcsec)
        self.geometry = geometry
        self.modulation_lambda_over_d = modulation_radius_lambda_over_d(
            modulation_arcsec, wavelength_nm, diameter_m
        )
        limit = geometry.max_modulation_lambda_over_d(FIELD_MARGIN_LAMBDA_OVER_D)
        if self.modulation_lambda_over_d > limit:
            max_arcsec = limit * lambda_over_d_rad(wavelength_nm, diameter_m) / ARCSEC_RAD
            raise ParameterError(
                "modulation_arcsec",
                f"{modulation_arcsec} arcsec is {self.modulation_lambda_over_d:.1f} lambda/D at "
                f"{wavelength_nm:g} nm, beyond the focal field of view (radius "
                f"{geometry.field_of_view_lambda_over_d / 2:g} lambda/D less a "
                f"{FIELD_MARGIN_LAMBDA_OVER_D:g} lambda/D margin); use <= {max_arcsec:.3f} "
                "arcsec or more phase pixels (oversampling)",
            )
        if n_modulation_points is None:
            n_modulation_points = default_modulation_points(self.modulation_lambda_over_d)
        if int(n_modulation_points) < 1:
            raise ParameterError("n_modulation_points", f"must be >= 1 (got {n_modulation_points})")
        self.n_modulation_points = int(n_modulation_points)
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
