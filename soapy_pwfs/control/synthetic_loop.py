"""A modal closed loop without optics: given turbulence and measurement errors per mode,
the residual, measurements and commands the package's loop would produce.

It runs the package's own :class:`~soapy_pwfs.control.integrator.Integrator` with the
frame order of :mod:`soapy_pwfs.loop` (residual of frame k with the command applied at
k, measurement, ``step``, the new command applied at k + 1), on a linear sensor
``m_k = OG r_k + e_k``. It is the reference the modal gain optimiser and the error
budget are tested against (brute-force gain scans on the same draws).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from soapy_pwfs.control.integrator import Integrator


@dataclass(frozen=True)
class SyntheticTelemetry:
    """(frames, modes) arrays of one synthetic run, nm.

    Attributes
    ----------
    residual : numpy.ndarray
        ``r_k = phi_k - a_k`` (the true modes).
    measured : numpy.ndarray
        ``m_k = OG r_k + e_k``.
    commands : numpy.ndarray
        ``a_k``, applied at frame k.
    """

    residual: np.ndarray
    measured: np.ndarray
    commands: np.ndarray


def simulate_modal_loop(
    turbulence_nm: np.ndarray,
    measurement_error_nm: np.ndarray | None,
    gains: float | np.ndarray,
    optical_gains: float | np.ndarray = 1.0,
    delay_frames: int = 1,
    leak: float = 0.0,
    gain_schedule=None,
) -> SyntheticTelemetry:
    """Run the modal loop on given sequences.

    Parameters
    ----------
    turbulence_nm : numpy.ndarray
        (frames, modes) turbulence ``phi``.
    measurement_error_nm : numpy.ndarray, optional
        (frames, modes) ``e``: noise, aliasing, ... in the estimate's units (nm).
    gains : float or numpy.ndarray
        Integrator gain per mode (``gain * modal_gain`` of the loop).
    optical_gains : float or numpy.ndarray
        OG per mode.
    delay_frames, leak :
        The integrator's.
    gain_schedule : callable, optional
        ``gain_schedule(k, measured_k, applied_k) -> gains or None`` called every frame
        before the integrator's step (an on-line gain law, e.g.
        ``ModalGainOptimizer.observe``); a returned array replaces the gains.
    """
    phi = np.asarray(turbulence_nm, dtype=float)
    n_frames, n_modes = phi.shape
    err = None if measurement_error_nm is None else np.asarray(measurement_error_nm, float)
    og = np.broadcast_to(np.asarray(optical_gains, dtype=float), (n_modes,))
    integrator = Integrator(n_modes, 1.0, delay_frames, leak)
    integrator.modal_gain = np.broadcast_to(np.asarray(gains, dtype=float), (n_modes,)).copy()
    residual = np.empty_like(phi)
    measured = np.empty_like(phi)
    commands = np.empty_like(phi)
    for k in range(n_frames):
        applied = integrator.commands
        commands[k] = applied
        residual[k] = phi[k] - applied
        measured[k] = og * residual[k] + (0.0 if err is None else err[k])
        if gain_schedule is not None:
            new = gain_schedule(k, measured[k], applied)
            if new is not None:
                integrator.modal_gain = np.asarray(new, dtype=float).copy()
        integrator.step(measured[k])
    return SyntheticTelemetry(residual, measured, commands)


def residual_mean_square(
    turbulence_nm: np.ndarray,
    measurement_error_nm: np.ndarray | None,
    gain_values: np.ndarray,
    optical_gains: float | np.ndarray = 1.0,
    delay_frames: int = 1,
    leak: float = 0.0,
    skip_frames: int = 0,
    chunk_columns: int = 4096,
) -> np.ndarray:
    """Brute-force scan: mean square residual of every mode for every gain, on the same
    draws (the loop of :func:`simulate_modal_loop`, many gains at once).

    Returns
    -------
    numpy.ndarray
        (n_gains, modes) mean of ``r_k^2`` over frames ``k >= skip_frames``, nm^2.
    """
    phi = np.asarray(turbulence_nm, dtype=float)
    n_frames, n_modes = phi.shape
    gain_values = np.asarray(gain_values, dtype=float)
    og = np.broadcast_to(np.asarray(optical_gains, dtype=float), (n_modes,))
    out = np.empty((len(gain_values), n_modes))
    per_chunk = max(1, chunk_columns // n_modes)
    for start in range(0, len(gain_values), per_chunk):
        g = gain_values[start : start + per_chunk]
        cols = len(g) * n_modes
        integrator = Integrator(cols, 1.0, delay_frames, leak)
        integrator.modal_gain = np.repeat(g, n_modes)
        og_cols = np.tile(og, len(g))
        total = np.zeros(cols)
        for k in range(n_frames):
            r = np.tile(phi[k], len(g)) - integrator.commands
            if k >= skip_frames:
                total += r * r
            e = 0.0 if measurement_error_nm is None else np.tile(measurement_error_nm[k], len(g))
            integrator.step(og_cols * r + e)
        out[start : start + len(g)] = (total / (n_frames - skip_frames)).reshape(len(g), n_modes)
    return out


def ar1_sequences(
    rng: np.random.Generator,
    n_frames: int,
    n_modes: int,
    coefficient: float,
    innovation_std: float | np.ndarray = 1.0,
) -> np.ndarray:
    """(frames, modes) stationary AR(1): ``x_k = a x_(k-1) + w_k`` (drawn from ``rng``),
    started from its stationary distribution."""
    from scipy import signal

    a = float(coefficient)
    w = rng.standard_normal((n_frames, n_modes)) * np.asarray(innovation_std, dtype=float)
    start = w[0] / np.sqrt(1.0 - a * a)
    x = signal.lfilter([1.0], [1.0, -a], w[1:], axis=0, zi=(a * start)[None, :])[0]
    return np.vstack([start[None, :], x])
