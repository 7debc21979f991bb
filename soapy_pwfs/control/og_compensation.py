"""Reconstruction that uses per-band optical gains (``control.optical_gain_compensation``).

With band ``b`` seen through its interaction matrix ``H_b`` and its optical gains
``G_b = diag(g_b)``, its slopes are ``s_b = H_b G_b t + n_b``. The gain-compensated
estimate is the joint (weighted) least-squares solution with the gain-scaled matrices:

``t_hat = (sum_b G_b A_b G_b)^-1 sum_b G_b H_b^T W_b s_b``,  ``A_b = H_b^T W_b H_b``

For decoupled modes this is ``sum_b w_b,i (m_b,i / g_b,i) / sum_b w_b,i``: each band's
own modal estimate divided by its gain, averaged with weights ``w = g^2 a`` (``a``: the
band's inverse noise variance for that mode, slope weights ``W_b`` included), so a band
that has lost a mode's signal stops weighing on it. With every gain 1 it is exactly the
``combined`` (``W = 1``) or ``weighted`` (``W = 1/var``) reconstructor, since without
truncation ``pinv(H) = (H^T W H)^-1 H^T W``.

The ``integrator`` variant keeps the scheme's own reconstructor and divides each mode's
integrator gain by the effective optical gain of that reconstructor,
``g_eff,i = sum_b a_b,i g_b,i / sum_b a_b,i``.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

#: Effective gains below this are compensated as this (at most 4x the loop gain).
MIN_EFFECTIVE_GAIN = 0.25

MODES = ("none", "estimate", "reconstructor", "integrator")


class GainCompensation:
    """Per-band reconstruction, on-line gain estimation and compensated estimates.

    Parameters
    ----------
    band_rows : sequence of slice
        Slope rows of each band.
    interaction : numpy.ndarray
        (n_slopes, n_modes) interaction matrix of all bands.
    estimator : object
        ``update(band_modes) -> gains (bands, modes)`` (e.g.
        :class:`~soapy_pwfs.control.og_estimator.BandOpticalGainEstimator`).
    mode : str
        One of :data:`MODES` other than ``none``.
    row_weights : numpy.ndarray, optional
        (n_slopes,) slope weights of the scheme (``weighted``: 1 / noise std).
    update_every : int
        Frames between rebuilds of the compensated reconstructor.
    band_matrices : sequence of numpy.ndarray, optional
        (n_modes, rows) pseudo-inverse of each band's rows of ``interaction``, when
        the caller has them already (a simulation's per-band telemetry uses the same
        ones); default: computed here.
    """

    def __init__(
        self,
        band_rows: Sequence[slice],
        interaction: np.ndarray,
        estimator,
        mode: str = "reconstructor",
        row_weights: np.ndarray | None = None,
        update_every: int = 10,
        band_matrices: Sequence[np.ndarray] | None = None,
    ) -> None:
        if mode not in MODES[1:]:
            raise ValueError(f"mode must be one of {list(MODES[1:])} (got {mode!r})")
        self.rows = list(band_rows)
        self.mode = mode
        self.estimator = estimator
        self.update_every = max(int(update_every), 1)
        h = np.asarray(interaction, dtype=float)
        w2 = np.ones(h.shape[0]) if row_weights is None else np.asarray(row_weights) ** 2
        # each band's own pseudo-inverse on its own slopes (what the estimator reads)
        if band_matrices is None:
            band_matrices = [np.linalg.pinv(h[r]) for r in self.rows]
        if len(band_matrices) != len(self.rows):
            raise ValueError(
                f"{len(band_matrices)} band matrices for {len(self.rows)} bands of slope rows"
            )
        self.band_matrices = [np.asarray(m, dtype=np.float32) for m in band_matrices]
        # H_b^T W_b per band, and the normal matrices A_b
        self.projectors = [(h[r] * w2[r, None]).T.astype(np.float32) for r in self.rows]
        self.normals = [h[r].T @ (h[r] * w2[r, None]) for r in self.rows]
        self.gains = np.ones((len(self.rows), h.shape[1]))
        self._frames = 0
        self._matrix_gains = self.gains.copy()
        self._matrix = self._solve_matrix(self._matrix_gains)

    def band_modes(self, slopes: np.ndarray) -> np.ndarray:
        """(bands, modes) each band's own modal estimate (nm RMS)."""
        s = slopes.astype(np.float32)
        return np.stack([cm @ s[r] for cm, r in zip(self.band_matrices, self.rows, strict=True)])

    def _solve_matrix(self, gains: np.ndarray) -> np.ndarray:
        normal = sum(g[:, None] * a * g[None, :] for g, a in zip(gains, self.normals, strict=True))
        return np.linalg.inv(normal)

    def effective_gain(self) -> np.ndarray:
        """(modes,) optical gain of the uncompensated joint reconstructor."""
        diag = np.stack([np.diag(a) for a in self.normals])
        return np.sum(diag * self.gains, axis=0) / np.sum(diag, axis=0)

    def integrator_gain_factor(self) -> np.ndarray:
        """(modes,) factor on the integrator gain (``integrator`` mode; else ones)."""
        if self.mode != "integrator":
            return np.ones(self.gains.shape[1])
        return 1.0 / np.clip(self.effective_gain(), MIN_EFFECTIVE_GAIN, 1.0)

    def update(self, slopes: np.ndarray, command_step_nm: np.ndarray | None = None) -> np.ndarray:
        """Feed one frame's slopes to the estimator; return the per-band modal estimates.

        ``command_step_nm`` is the DM command change applied this frame (only the
        ``dm_steps`` estimator reads it).
        """
        modes = self.band_modes(slopes)
        if command_step_nm is None:
            gains = self.estimator.update(modes)
        else:
            gains = self.estimator.update(modes, command_step_nm)
        self.gains = np.asarray(gains, dtype=float)
        self._frames += 1
        if self.mode == "reconstructor" and self._frames % self.update_every == 0:
            self._matrix_gains = self.gains.copy()
            self._matrix = self._solve_matrix(self._matrix_gains)
        return modes

    def reconstruct(self, slopes: np.ndarray) -> np.ndarray:
        """Gain-compensated modal estimate (nm RMS) of one slope vector.

        Uses the gains of the last rebuild, so matrix and right-hand side agree.
        """
        s = slopes.astype(np.float32)
        rhs = sum(
            g * (p @ s[r])
            for g, p, r in zip(self._matrix_gains, self.projectors, self.rows, strict=True)
        )
        return self._matrix @ rhs
