"""Per-frame modal telemetry of the frame loop: true and measured modes, each band's
own reconstruction, on-line optical gains.

True modal coefficients are projected in blocks of :data:`TRUE_MODE_BLOCK_FRAMES`
frames (telemetry only, never fed back): one pass over the (modes x pixels) matrix per
block instead of one per frame, its largest cost.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from soapy_pwfs.assembly.build import Components
from soapy_pwfs.loop.reconstruction import Reconstruction

#: Frames whose residuals are projected on the modes together, for the true-mode
#: telemetry. Above 1, the matrix-matrix product rounds in another order than
#: frame-by-frame products (float32 last bits of ``true_modes_nm``, never fed back into
#: the loop); 1 projects each frame alone.
TRUE_MODE_BLOCK_FRAMES = 32


class ModalTelemetry:
    """Per-frame modal telemetry: true and measured modes, each band's own
    reconstruction, on-line optical gains (each kept only when it applies)."""

    def __init__(
        self,
        components: Components,
        n_frames: int,
        keep_modes: bool,
        band_matrices: list[tuple[slice, np.ndarray]],
        reconstruction: Reconstruction,
    ) -> None:
        n_modes = components.dm.n_modes
        self.keep_modes = keep_modes
        self.true_modes = np.zeros((n_frames, n_modes), np.float32) if keep_modes else None
        self.truth = (
            _BlockProjection(components.dm, self.true_modes, TRUE_MODE_BLOCK_FRAMES)
            if keep_modes
            else None
        )
        self.measured = np.zeros((n_frames, n_modes), np.float32) if keep_modes else None
        # Per-band reconstructions give per-wavelength optical gains; only when the
        # scheme keeps the bands apart.
        self.band_matrices = band_matrices
        self.band_measured = (
            np.zeros((n_frames, len(self.band_matrices), n_modes), np.float32)
            if self.band_matrices
            else None
        )
        self.reconstruction = reconstruction
        self.compensation = reconstruction.compensation
        self.gains = (
            np.zeros((n_frames, len(self.compensation.rows), n_modes), np.float32)
            if self.compensation is not None
            else None
        )

    def record(
        self, k: int, estimate: np.ndarray, slopes: np.ndarray, submit: Callable[..., None]
    ) -> None:
        """Keep frame ``k``'s estimates; ``submit(func, *args)`` runs the band
        reconstructions on a side thread."""
        if self.gains is not None:
            self.gains[k] = self.compensation.gains
        if self.keep_modes:
            self.measured[k] = estimate
        if self.band_matrices:
            if self.reconstruction.band_modes is not None:
                # the compensation's band estimates are the same products, made already
                self.band_measured[k] = self.reconstruction.band_modes
            else:
                submit(self._record_bands, k, slopes)

    def _record_bands(self, k: int, slopes: np.ndarray) -> None:
        for b, (rows, matrix) in enumerate(self.band_matrices):
            self.band_measured[k, b] = matrix @ slopes[rows].astype(np.float32)

    def arrays(self, done: int) -> dict[str, np.ndarray | None]:
        """The ``LoopResult`` fields of the first ``done`` frames."""

        def first(a: np.ndarray | None) -> np.ndarray | None:
            return None if a is None else a[:done]

        return {
            "true_modes_nm": first(self.true_modes),
            "measured_modes_nm": first(self.measured),
            "band_measured_modes_nm": first(self.band_measured),
            "estimated_optical_gains": first(self.gains),
        }


class _BlockProjection:
    """True modes of the residuals, projected in blocks of frames into ``out`` rows."""

    def __init__(self, dm, out: np.ndarray, block_frames: int) -> None:
        self.dm = dm
        self.out = out
        n = dm.pupil.shape[0]
        self.block_frames = max(1, int(block_frames))
        # float32, as ModalDM.project reads its input
        self._stack = (
            np.empty((self.block_frames, n, n), np.float32) if self.block_frames > 1 else None
        )
        self._first = 0
        self._count = 0

    def add(self, k: int, residual: np.ndarray) -> None:
        """Queue frame ``k``'s residual (frames arrive in order)."""
        if self._stack is None:
            self.out[k] = self.dm.project(residual)
            return
        if self._count == 0:
            self._first = k
        self._stack[self._count] = residual
        self._count += 1
        if self._count == len(self._stack):
            self.flush()

    def flush(self) -> None:
        """Project the queued residuals."""
        if self._count:
            rows = slice(self._first, self._first + self._count)
            self.out[rows] = self.dm.project(self._stack[: self._count])
            self._count = 0
