"""A deformable mirror of actuators whose modal basis never needs a (modes x pixels) array.

The KL DM of :mod:`soapy_pwfs.physics.dm` stores every mode on the pupil: ``modes x pixels``
floats, 50 MB at 8 m but 27 GB for an ELT's 12 000 modes at 750 phase px. This mirror
stores instead

- the **influence functions** of its actuators as a sparse ``(pupil px, actuators)``
  matrix ``F`` (Gaussian, ``coupling`` at the neighbour, cut at 2.5 pitches: about 20
  non-zeros per pupil pixel whatever the telescope), and
- a **KL basis in actuator space**: ``(actuators, modes)`` commands ``V``, the modes of
  the mirror that diagonalise the von Karman covariance of the turbulence at the
  actuators and are orthonormal over the pupil (unit RMS, piston removed).

A mode on the pupil is ``F v`` minus its pupil mean; the mirror's OPD for modal
commands ``c`` is ``F (V c)`` minus its mean, and the projection of an OPD is
``V^T F^T opd / n`` (the same with the piston removed): two sparse products and one
small dense one per frame instead of a ``modes x pixels`` product.

**The basis.** With ``G = F'^T F' / n`` (``F'`` the influence functions less their
pupil means: the geometric covariance of piston-free mirror shapes) and ``C`` the phase
covariance between actuator positions (von Karman, outer scale ``L0``; ``r0`` only
scales it), the modes solve ``V^T G V = I`` (orthonormal on the pupil) and
``V^T G C G V`` diagonal (uncorrelated for the turbulence sampled at the actuators):
with ``G = Q L Q^T`` (the directions the pupil sees: eigenvalues above 1e-6 of the
largest), ``V = Q L^-1/2 U`` where ``U`` diagonalises ``L^1/2 Q^T C Q L^1/2``, sorted by
decreasing variance (tip and tilt first). This is the "KL of the DM" of OOPAO and
COMPASS (the turbulence seen through the mirror's own space), not the continuous KL of
aotools: both start at tip and tilt and agree on the low orders; the mirror version
has no modes the actuators cannot make.

Units: OPD and commands in nm (a command is the mode's RMS OPD over the pupil).
"""

from __future__ import annotations

import math

import numpy as np
import scipy.sparse
from scipy.special import gamma, kv

from soapy_pwfs.errors import ParameterError

#: Influence functions are cut where they fall below coupling ** (CUT_PITCHES ** 2).
CUT_PITCHES = 2.5

#: Directions of G below this fraction of its largest eigenvalue are invisible.
VISIBLE_FRACTION = 1e-6


def default_actuators_across(n_modes: int) -> int:
    """Actuators across the diameter for ``n_modes`` modes: about 1.6 x as many inside.

    ``N = ceil(sqrt(2 n_modes)) + 1``: the pi/4 N^2 actuators of the grid give ~1.6
    n_modes, so the highest modes are still well inside the mirror's reach.
    """
    return math.ceil(math.sqrt(2.0 * n_modes)) + 1


def actuator_positions(
    n_across: int, diameter_m: float, central_obstruction: float
) -> tuple[np.ndarray, float]:
    """Fried-geometry actuator positions (m) that reach the pupil, and the pitch (m).

    ``n_across`` actuators span the diameter edge to edge; those within one pitch of
    the annulus are kept (the outer ring shapes the edge).
    """
    if n_across < 3:
        raise ParameterError("actuators_across", f"must be >= 3 (got {n_across})")
    pitch = diameter_m / (n_across - 1)
    axis = (np.arange(n_across) - (n_across - 1) / 2) * pitch
    x, y = np.meshgrid(axis, axis)
    r = np.hypot(x, y)
    outer = diameter_m / 2 + pitch
    inner = max(0.0, central_obstruction * diameter_m / 2 - pitch)
    keep = (r <= outer) & (r >= inner)
    return np.column_stack([x[keep], y[keep]]), pitch


def influence_matrix(
    pupil: np.ndarray, diameter_m: float, positions_m: np.ndarray, pitch_m: float, coupling: float
) -> scipy.sparse.csr_matrix:
    """Sparse ``(pupil px inside, actuators)`` Gaussian influence functions (float32).

    ``h(r) = coupling ** ((r / pitch) ** 2)``, cut at ``CUT_PITCHES`` pitches; pixel
    centres at ``(i + 0.5) dx - D/2``.
    """
    if not 0.0 < coupling < 1.0:
        raise ParameterError("coupling", f"must be in (0, 1) (got {coupling})")
    n = pupil.shape[0]
    dx = diameter_m / n
    inside = pupil > 0
    index = -np.ones(pupil.shape, dtype=np.int64)
    index[inside] = np.arange(int(inside.sum()))
    centres = (np.arange(n) + 0.5) * dx - diameter_m / 2
    reach = CUT_PITCHES * pitch_m
    log_c = math.log(coupling)
    rows, cols, values = [], [], []
    for k, (ax, ay) in enumerate(positions_m):
        i0, i1 = np.searchsorted(centres, [ay - reach, ay + reach])
        j0, j1 = np.searchsorted(centres, [ax - reach, ax + reach])
        if i0 >= i1 or j0 >= j1:
            continue
        yy, xx = np.meshgrid(centres[i0:i1] - ay, centres[j0:j1] - ax, indexing="ij")
        r2 = (xx**2 + yy**2) / pitch_m**2
        box = index[i0:i1, j0:j1]
        use = (box >= 0) & (r2 <= CUT_PITCHES**2)
        rows.append(box[use])
        cols.append(np.full(int(use.sum()), k))
        values.append(np.exp(log_c * r2[use]))
    shape = (int(inside.sum()), len(positions_m))
    if not rows:
        return scipy.sparse.csr_matrix(shape, dtype=np.float32)
    return scipy.sparse.csr_matrix(
        (np.concatenate(values).astype(np.float32), (np.concatenate(rows), np.concatenate(cols))),
        shape=shape,
    )


def von_karman_covariance(distance_m: np.ndarray, L0_m: float) -> np.ndarray:
    """Von Karman phase covariance against separation, in units of ``(r0)^-5/3`` rad^2.

    ``B(r) = (L0)^5/3 c (2 pi r / L0)^5/6 K_5/6(2 pi r / L0)`` with
    ``c = 2^(1/6) Gamma(11/6) / pi^(8/3) (24/5 Gamma(6/5))^(5/6)``; multiply by
    ``r0^-5/3`` for rad^2 at the wavelength of ``r0``. The limit at r = 0 is taken.
    """
    if not (math.isfinite(L0_m) and L0_m > 0):
        raise ParameterError("L0_m", f"must be a finite outer scale > 0 m (got {L0_m})")
    c = 2 ** (1 / 6) * gamma(11 / 6) / math.pi ** (8 / 3) * (24 / 5 * gamma(6 / 5)) ** (5 / 6)
    x = 2 * math.pi * np.asarray(distance_m, dtype=float) / L0_m
    out = np.empty_like(x)
    zero = x < 1e-10
    out[zero] = 2 ** (-1 / 6) * gamma(5 / 6)  # lim x^5/6 K_5/6(x)
    out[~zero] = x[~zero] ** (5 / 6) * kv(5 / 6, x[~zero])
    return L0_m ** (5 / 3) * c * out


def actuator_kl_basis(
    influence: scipy.sparse.csr_matrix,
    positions_m: np.ndarray,
    L0_m: float,
    n_modes: int,
) -> tuple[np.ndarray, np.ndarray]:
    """KL commands ``V`` (actuators, modes) and each mode's turbulence variance.

    Returns
    -------
    tuple of numpy.ndarray
        ``V`` float64 ``(n_actuators, n_modes)``, and the relative variance of each mode
        (decreasing; units of ``r0^-5/3``).
    """
    n_px = influence.shape[0]
    f64 = influence.astype(np.float64)
    means = np.asarray(f64.sum(axis=0)).ravel() / n_px
    gram = (f64.T @ f64).toarray() / n_px - np.outer(means, means)
    eigval, eigvec = np.linalg.eigh(gram)
    visible = eigval > VISIBLE_FRACTION * eigval[-1]
    if n_modes > int(visible.sum()) - 1:
        raise ParameterError(
            "n_modes",
            f"the mirror makes {int(visible.sum()) - 1} modes on this pupil (got {n_modes}); "
            "raise dm.actuators_across or lower dm.n_modes",
        )
    q, lam = eigvec[:, visible], eigval[visible]
    separation = np.hypot(*(positions_m[:, None, :] - positions_m[None, :, :]).transpose(2, 0, 1))
    covariance = von_karman_covariance(separation, L0_m)
    half = q * np.sqrt(lam)
    variance, u = np.linalg.eigh(half.T @ covariance @ half)
    order = np.argsort(variance)[::-1][:n_modes]
    basis = canonical_degenerate_modes((q / np.sqrt(lam)) @ u[:, order], variance[order])
    return basis, variance[order]


#: Modes whose variances agree to this relative tolerance form one degenerate set.
DEGENERATE_RTOL = 1e-6


def canonical_degenerate_modes(basis: np.ndarray, variance: np.ndarray) -> np.ndarray:
    """The same modes, with every degenerate set rotated to a basis fixed by the pupil.

    Modes of equal variance (tip and tilt, the pairs a symmetric pupil makes) are any
    rotation of each other for the eigensolver, which may pick another one for another
    thread count. Each set of ``k`` is rotated so that its commands on ``k`` probe
    actuators (the largest command norms in the set, a rotation-invariant choice, ties
    by index) form a lower-triangular matrix with a positive diagonal; a single mode
    gets its largest command positive.
    """
    out = basis.copy()
    start = 0
    n = basis.shape[1]
    while start < n:
        stop = start + 1
        while stop < n and abs(variance[stop] - variance[start]) <= DEGENERATE_RTOL * abs(
            variance[start]
        ):
            stop += 1
        block = out[:, start:stop]
        norms = np.round(np.linalg.norm(block, axis=1), 9)
        probes = np.lexsort((np.arange(len(norms)), -norms))[: stop - start]
        q, r = np.linalg.qr(block[probes].T)
        q *= np.sign(np.diag(r))[None, :]
        out[:, start:stop] = block @ q
        start = stop
    return out


class ActuatorDM:
    """Mirror of actuators driven through a KL basis of its own space (see module).

    Parameters
    ----------
    influence : scipy.sparse.csr_matrix
        ``(pupil px inside, actuators)`` influence functions (OPD per unit command).
    basis : numpy.ndarray
        ``(actuators, modes)`` commands of each mode (unit RMS over the pupil).
    pupil : numpy.ndarray
        ``(n, n)`` pupil amplitude.
    """

    def __init__(
        self, influence: scipy.sparse.csr_matrix, basis: np.ndarray, pupil: np.ndarray
    ) -> None:
        self.pupil = np.asarray(pupil, dtype=float)
        self._inside = self.pupil > 0
        self._influence = influence.astype(np.float32).tocsr()
        self._influence_t = self._influence.T.tocsr()
        self._n_px = self._influence.shape[0]
        self._means = (np.asarray(self._influence.sum(axis=0)).ravel() / self._n_px).astype(
            np.float32
        )
        # float32 as the KL DM: 7 digits on a micron-scale OPD is far below a nanometre.
        self.basis = np.ascontiguousarray(basis, dtype=np.float32)

    @property
    def n_modes(self) -> int:
        """Number of controlled modes."""
        return self.basis.shape[1]

    @property
    def n_actuators(self) -> int:
        """Number of actuators."""
        return self.basis.shape[0]

    @property
    def nbytes(self) -> int:
        """Bytes held by the influence functions and the basis."""
        f = self._influence
        return int(2 * (f.data.nbytes + f.indices.nbytes + f.indptr.nbytes) + self.basis.nbytes)

    def actuator_commands(self, commands_nm: np.ndarray) -> np.ndarray:
        """Actuator commands (nm per unit influence) of modal commands (nm RMS)."""
        return self.basis @ np.asarray(commands_nm, dtype=np.float32)

    def opd_nm(self, commands_nm: np.ndarray) -> np.ndarray:
        """Mirror OPD (n, n) in nm for modal commands (nm RMS), piston-free."""
        x = self.actuator_commands(commands_nm)
        out = np.zeros(self.pupil.shape)
        out[self._inside] = self._influence @ x - float(self._means @ x)
        return out

    def project(self, opd_nm: np.ndarray) -> np.ndarray:
        """Modal coefficients (nm RMS) of an OPD (``(..., n, n)``), orthogonal projection."""
        values = np.asarray(opd_nm, dtype=np.float32)[..., self._inside]
        flat = values.reshape(-1, self._n_px)
        on_actuators = (self._influence_t @ flat.T).T - np.outer(flat.sum(axis=1), self._means)
        coefficients = (on_actuators @ self.basis).astype(float) / self._n_px
        return coefficients.reshape(*values.shape[:-1], self.n_modes)

    def mode(self, index: int) -> np.ndarray:
        """Mode ``index`` on the pupil, (n, n) (for figures and checks)."""
        eye = np.zeros(self.n_modes)
        eye[index] = 1.0
        return self.opd_nm(eye)
