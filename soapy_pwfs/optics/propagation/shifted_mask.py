"""Shifted-mask propagation: one forward 2-D FFT per band, one inverse per point.

``|IFFT(shift(F, m) * M)|^2 = |IFFT(F * M(v + m))|^2``: moving the mask instead of the
PSF lets one forward FFT of each band serve all of its modulation points. Every
(field, point) pair is one inverse FFT, run in batches of ``chunk_bytes``.
"""

from __future__ import annotations

import math

import numpy as np

from soapy_pwfs.optics.fft import FFTBackend
from soapy_pwfs.optics.kernels import KernelSet
from soapy_pwfs.optics.propagation.base import PropagationMethod
from soapy_pwfs.optics.propagation.layout import PropagationLayout


def items_per_chunk(n_items: int, fft_size: int, complex_dtype, chunk_bytes: int) -> int:
    """FFTs per batched inverse transform: ``n_items`` split into equal chunks of at
    most ``chunk_bytes`` of buffer each."""
    item_bytes = fft_size**2 * np.dtype(complex_dtype).itemsize
    max_items = max(1, chunk_bytes // item_bytes)
    n_chunks = math.ceil(n_items / max_items)
    return math.ceil(n_items / n_chunks)


class ShiftedMaskPropagation(PropagationMethod):
    """The shifted-mask model with 2-D FFTs (returns full-resolution images).

    Parameters
    ----------
    layout : PropagationLayout
        Shared grids, pupil, bands and points.
    backend : FFTBackend
        FFT plans and precision.
    kernels : KernelSet
        Field writing, mask filling and accumulation loops.
    chunk_bytes : int
        FFT buffer per batched inverse transform, bytes.
    """

    def __init__(
        self,
        layout: PropagationLayout,
        backend: FFTBackend,
        kernels: KernelSet,
        chunk_bytes: int,
    ) -> None:
        super().__init__(layout, backend, kernels, chunk_bytes)
        self.mask_y, self.mask_x = layout.face_masks(shifted=True)

    def propagate(
        self, opd: np.ndarray, bin_factor: int = 1, per_point: bool = False
    ) -> np.ndarray:
        """Sum over points of ``|pupil field|^2``, (N*band, size, size), unscaled;
        ``per_point``: each point's own, (N*points, size, size)."""
        lay, k = self.layout, self.kernels
        n_bands = lay.n_bands
        n_fields = len(opd) * n_bands
        size = lay.fft_size
        forward = self.backend.plan((n_fields, size, size), forward=True)
        fields = forward.buffer
        fields[...] = 0
        for i, screen in enumerate(opd):
            for band in range(n_bands):
                lay.write_field(k, fields[i * n_bands + band], screen, band)
        forward.execute()

        # Every (field, modulation point) pair is one inverse FFT.
        field_index = np.repeat(
            np.arange(n_fields), lay.n_points[np.tile(np.arange(n_bands), len(opd))]
        )
        point_index = np.concatenate(
            [
                np.arange(lay.first_point[b], lay.first_point[b + 1])
                for _ in range(len(opd))
                for b in range(n_bands)
            ]
        )
        n_points = len(lay.points_px)
        target = (field_index // n_bands) * n_points + point_index if per_point else field_index
        n_out = len(opd) * n_points if per_point else n_fields
        intensity = np.zeros((n_out, size, size), dtype=self.backend.real_dtype)
        per_chunk = items_per_chunk(
            len(field_index), size, self.backend.complex_dtype, self.chunk_bytes
        )
        inverse = self.backend.plan((per_chunk, size, size), forward=False)
        for lo in range(0, len(field_index), per_chunk):
            hi = min(lo + per_chunk, len(field_index))
            f_idx = field_index[lo:hi]
            k.fill_masked_fields(
                fields, f_idx, point_index[lo:hi], self.mask_x, self.mask_y, inverse.buffer, hi - lo
            )
            inverse.execute()
            k.accumulate_intensity(inverse.buffer, target[lo:hi], hi - lo, intensity)
        return intensity
