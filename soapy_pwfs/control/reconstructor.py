"""Control matrices: SVD pseudo-inverse with truncation, noise weighting, MMSE.

Truncation pitfall (docs/design.md, section 4): with a modulated pyramid and a modal KL
interaction matrix, the *smallest* singular values belong to the *lowest* orders
(tip, tilt, focus), which a modulated pyramid senses least. Zeroing a fixed count of
the smallest singular values, as the paper did (42), can leave tip-tilt uncontrolled.
:attr:`ControlMatrix.removed_modes` says which KL modes a truncation takes away.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from soapy_pwfs.errors import ParameterError


@dataclass(frozen=True)
class ControlMatrix:
    """A reconstructor and what its construction removed.

    Attributes
    ----------
    matrix : numpy.ndarray
        (n_modes, n_slopes): modal estimate (nm RMS) = matrix @ slopes.
    singular_values : numpy.ndarray
        Singular values of the (weighted) interaction matrix, descending.
    n_removed : int
        Singular values set to zero.
    removed_modes : tuple of int
        KL mode indices (0 = tip) with more than half their weight in the removed
        subspace: modes the loop will not correct.
    """

    matrix: np.ndarray
    singular_values: np.ndarray
    n_removed: int
    removed_modes: tuple[int, ...]

    @property
    def condition_number(self) -> float:
        """Ratio of the largest to the smallest kept singular value."""
        kept = self.singular_values[: len(self.singular_values) - self.n_removed]
        return float(kept[0] / kept[-1]) if len(kept) else float("inf")


def svd_control_matrix(
    interaction: np.ndarray,
    truncate_count: int = 0,
    rcond: float | None = None,
    row_weights: np.ndarray | None = None,
) -> ControlMatrix:
    """Pseudo-inverse of an interaction matrix by SVD.

    Parameters
    ----------
    interaction : numpy.ndarray
        (n_slopes, n_modes) slopes per nm RMS of each mode.
    truncate_count : int
        Zero this many of the smallest singular values (the paper: 42).
    rcond : float, optional
        Also zero singular values below ``rcond * s_max``.
    row_weights : numpy.ndarray, optional
        (n_slopes,) weights (1 / noise std) for a weighted least-squares reconstructor.

    Returns
    -------
    ControlMatrix
    """
    im = np.asarray(interaction, dtype=float)
    n_modes = im.shape[1]
    if not 0 <= int(truncate_count) < n_modes:
        raise ParameterError(
            "svd_truncate_count", f"must be in [0, {n_modes - 1}] (got {truncate_count})"
        )
    if rcond is not None and not 0.0 <= rcond < 1.0:
        raise ParameterError("svd_rcond", f"must be in [0, 1) (got {rcond})")
    w = np.ones(im.shape[0]) if row_weights is None else np.asarray(row_weights, dtype=float)
    u, s, vt = np.linalg.svd(im * w[:, None], full_matrices=False)
    keep = np.ones(len(s), dtype=bool)
    if truncate_count:
        keep[len(s) - int(truncate_count) :] = False
    if rcond is not None:
        keep &= s >= rcond * s[0]
    inv = np.where(keep, 1.0 / np.where(s > 0, s, 1.0), 0.0)
    matrix = (vt.T * inv[None, :]) @ (u.T * w[None, :])
    removed_weight = np.sum(vt[~keep] ** 2, axis=0)  # per KL mode
    removed = tuple(int(i) for i in np.flatnonzero(removed_weight > 0.5))
    return ControlMatrix(matrix, s, int((~keep).sum()), removed)


def normal_equations_control_matrix(
    interaction: np.ndarray,
    truncate_count: int = 0,
    rcond: float | None = None,
    row_weights: np.ndarray | None = None,
    chunk_rows: int = 1024,
) -> ControlMatrix:
    """:func:`svd_control_matrix` without the SVD's ``(n_slopes, n_modes)`` factor.

    The normal matrix ``N = (W H)^T (W H)`` is summed over blocks of ``chunk_rows`` slope
    rows, and its eigen-decomposition ``N = V S^2 V^T`` gives the right singular vectors
    and the singular values of ``W H``; the control matrix is then
    ``V S^-2 V^T H^T W^2`` over the kept values (the same truncation rules), made block by
    block in a second pass. Memory: two ``(n_modes, n_modes)`` matrices and the control
    matrix, never a second copy of the interaction matrix (the SVD holds ``U``, as large
    as it); ``interaction`` may be a memory map. Exact in exact arithmetic; in float64
    its relative error against the SVD grows as ``kappa^2 eps`` with the kept condition
    number ``kappa`` (1e-12 at ``kappa = 100``: ``tests/test_control.py``; 2e-14 on the
    shipped 8 m matrices, ``kappa`` 6-12), so keep ``kappa`` below about 1e5 or use the
    SVD.

    Parameters
    ----------
    interaction, truncate_count, rcond, row_weights
        As :func:`svd_control_matrix`.
    chunk_rows : int
        Slope rows summed at once (bounds the temporary memory).
    """
    im = np.asarray(interaction)
    n_slopes, n_modes = im.shape
    if not 0 <= int(truncate_count) < n_modes:
        raise ParameterError(
            "svd_truncate_count", f"must be in [0, {n_modes - 1}] (got {truncate_count})"
        )
    if rcond is not None and not 0.0 <= rcond < 1.0:
        raise ParameterError("svd_rcond", f"must be in [0, 1) (got {rcond})")
    w = np.ones(n_slopes) if row_weights is None else np.asarray(row_weights, dtype=float)
    blocks = [
        slice(a, min(a + int(chunk_rows), n_slopes)) for a in range(0, n_slopes, int(chunk_rows))
    ]
    normal = np.zeros((n_modes, n_modes))
    for rows in blocks:  # first pass: N = (W H)^T (W H)
        block = np.asarray(im[rows], dtype=float) * w[rows, None]
        normal += block.T @ block
    eigenvalues, v = np.linalg.eigh(normal)
    order = np.argsort(eigenvalues)[::-1]  # descending, as singular values
    eigenvalues, v = np.clip(eigenvalues[order], 0.0, None), v[:, order]
    s = np.sqrt(eigenvalues)
    keep = np.ones(len(s), dtype=bool)
    if truncate_count:
        keep[len(s) - int(truncate_count) :] = False
    if rcond is not None:
        keep &= s >= rcond * s[0]
    inv = np.where(keep & (eigenvalues > 0), 1.0 / np.where(eigenvalues > 0, eigenvalues, 1.0), 0.0)
    kept = v[:, inv > 0]
    inverse_normal = (kept * inv[inv > 0][None, :]) @ kept.T  # V S^-2 V^T, kept values
    matrix = np.empty((n_modes, n_slopes))
    for rows in blocks:  # second pass: C = V S^-2 V^T H^T W^2, block by block
        block = np.asarray(im[rows], dtype=float) * (w[rows] ** 2)[:, None]
        matrix[:, rows] = inverse_normal @ block.T
    removed_weight = np.sum(v[:, ~keep] ** 2, axis=1)  # per KL mode
    removed = tuple(int(i) for i in np.flatnonzero(removed_weight > 0.5))
    return ControlMatrix(matrix, s, int((~keep).sum()), removed)


def mmse_control_matrix(
    interaction: np.ndarray, noise_variance: np.ndarray, mode_variance: np.ndarray
) -> ControlMatrix:
    """Minimum-variance (MAP) reconstructor ``(H^T Cn^-1 H + Cphi^-1)^-1 H^T Cn^-1``.

    Parameters
    ----------
    interaction : numpy.ndarray
        (n_slopes, n_modes).
    noise_variance : numpy.ndarray
        (n_slopes,) slope noise variance.
    mode_variance : numpy.ndarray
        (n_modes,) prior variance of each mode, nm^2.
    """
    h = np.asarray(interaction, dtype=float)
    inv_n = 1.0 / np.asarray(noise_variance, dtype=float)
    normal = h.T @ (h * inv_n[:, None]) + np.diag(1.0 / np.asarray(mode_variance, dtype=float))
    matrix = np.linalg.solve(normal, h.T * inv_n[None, :])
    s = np.linalg.svd(h * np.sqrt(inv_n)[:, None], compute_uv=False)
    return ControlMatrix(matrix, s, 0, ())
