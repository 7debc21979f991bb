"""The paper's literal model: tilt the pupil for each point, two 2-D FFTs per point.

Slow and kept as the reference the shifted-mask methods are tested against. It runs
in double precision with NumPy's FFT whatever the backend, and takes its field-writing
and accumulation loops from the chosen kernels like every other method.
"""

from __future__ import annotations

import numpy as np

from soapy_pwfs.optics.fft import FFTBackend
from soapy_pwfs.optics.kernels import KernelSet
from soapy_pwfs.optics.propagation.base import PropagationMethod
from soapy_pwfs.optics.propagation.layout import PropagationLayout


class DirectPropagation(PropagationMethod):
    """Reference tilted-pupil model (returns full-resolution images).

    Parameters
    ----------
    layout : PropagationLayout
        Shared grids, pupil, bands and points.
    backend : FFTBackend
        Unused for the transforms (NumPy, double precision); kept for the common
        signature.
    kernels : KernelSet
        Field writing and accumulation loops.
    chunk_bytes : int
        Unused (one point at a time).
    """

    def __init__(
        self,
        layout: PropagationLayout,
        backend: FFTBackend,
        kernels: KernelSet,
        chunk_bytes: int,
    ) -> None:
        super().__init__(layout, backend, kernels, chunk_bytes)
        # The pupil is tilted instead; the mask stays put (one per band).
        mask_y, mask_x = layout.face_masks(shifted=False)
        first = layout.first_point[:-1]
        self.band_masks = [mask_y[p][:, None] * mask_x[p][None, :] for p in first]
        # The tilted pupil amplitudes, so that one kernel call writes each tilted field.
        self.tilted_pupils = layout.pupil_ramp.astype(complex) * layout.pupil_tilts()

    def propagate(
        self, opd: np.ndarray, bin_factor: int = 1, per_point: bool = False
    ) -> np.ndarray:
        """Sum over points of ``|pupil field|^2``, (N*band, size, size), unscaled;
        ``per_point``: each point's own, (N*points, size, size)."""
        lay, k = self.layout, self.kernels
        size = lay.fft_size
        start = lay.geometry.input_start_px
        n_points = len(lay.points_px)
        out = np.zeros((len(opd) * (n_points if per_point else lay.n_bands), size, size))
        field = np.zeros((size, size), dtype=complex)
        target = np.zeros(1, dtype=np.int64)
        for i, screen in enumerate(opd):
            for band in range(lay.n_bands):
                target[0] = i * lay.n_bands + band
                phase_per_nm = float(lay.phase_per_nm[band])
                for p in range(lay.first_point[band], lay.first_point[band + 1]):
                    if per_point:
                        target[0] = i * n_points + p
                    k.write_pupil_field(
                        field, start, start, self.tilted_pupils[p], screen, phase_per_nm
                    )
                    focal = np.fft.fft2(field) * self.band_masks[band]
                    pupil_field = np.fft.ifft2(focal) * size**2
                    k.accumulate_intensity(pupil_field[None], target, 1, out)
        return out
