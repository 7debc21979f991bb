"""Pseudo-open-loop (POL) modal sequences from closed-loop telemetry.

Alignment (:mod:`soapy_pwfs.loop`): at frame ``k`` the sensor sees the residual
``r_k = phi_k - a_k``, ``a_k`` being the command *applied at frame k* (the integrator's
``commands`` before ``step(m_k)``), and returns ``m_k = OG r_k + n_k``. Hence

    phi_hat_k = m_k / OG + a_k = phi_k + n_k / OG

exactly, whatever the gains, delay or leak were: no transfer function is inverted, only
the command of the same frame is added back. The noise enters divided by the optical
gain, so the POL noise floor is the measurement noise over OG^2.

Telemetry of a run (``LoopResult``) holds ``m`` (``measured_modes_nm``) but not ``a``;
:func:`rebuild_commands` re-runs the integrator recursion on ``m`` with the same
arithmetic as :class:`~soapy_pwfs.control.integrator.Integrator` (bit-identical for the
same gains).
"""

from __future__ import annotations

import numpy as np


def pseudo_open_loop(
    measured_modes_nm: np.ndarray,
    applied_commands_nm: np.ndarray,
    optical_gains: float | np.ndarray = 1.0,
) -> np.ndarray:
    """``m_k / OG + a_k`` (frames, modes), nm: the turbulence plus the noise over OG.

    Parameters
    ----------
    measured_modes_nm : numpy.ndarray
        (frames, modes) modal estimates ``m_k``.
    applied_commands_nm : numpy.ndarray
        (frames, modes) the commands applied at the same frames ``a_k``.
    optical_gains : float or numpy.ndarray
        Optical gain of the modal estimate, scalar or (modes,) (1 when the reconstructor
        compensates it already).
    """
    m = np.asarray(measured_modes_nm, dtype=float)
    a = np.asarray(applied_commands_nm, dtype=float)
    if m.shape != a.shape:
        raise ValueError(f"measured {m.shape} and commands {a.shape} must have the same shape")
    return m / np.asarray(optical_gains, dtype=float) + a


def rebuild_commands(
    measured_modes_nm: np.ndarray,
    gains: float | np.ndarray,
    delay_frames: int = 1,
    leak: float = 0.0,
) -> np.ndarray:
    """The commands applied at each frame, from the measurements and the gains.

    The recursion of :class:`~soapy_pwfs.control.integrator.Integrator` from flat
    commands: ``c <- (1 - leak) c + g m_(k + 1 - d)`` after frame k, applied at k + 1.

    Parameters
    ----------
    measured_modes_nm : numpy.ndarray
        (frames, modes).
    gains : float or numpy.ndarray
        Integrator gain times any per-mode factor (``gain * modal_gain``): scalar,
        (modes,), or (frames, modes) for the gain used in the step of each frame.
    delay_frames, leak :
        ``control.delay_frames``, ``control.leak``.

    Returns
    -------
    numpy.ndarray
        (frames, modes) ``a_k``; row 0 is zero.
    """
    m = np.asarray(measured_modes_nm, dtype=float)
    n_frames = m.shape[0]
    g = np.broadcast_to(np.asarray(gains, dtype=float), m.shape)
    d = int(delay_frames)
    out = np.zeros_like(m)
    commands = np.zeros(m.shape[1:])
    for k in range(n_frames - 1):
        due = m[k + 1 - d] if k + 1 - d >= 0 else np.zeros(m.shape[1:])
        commands = (1.0 - leak) * commands + g[k] * due
        out[k + 1] = commands
    return out
