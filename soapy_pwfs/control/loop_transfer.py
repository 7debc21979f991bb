"""Sampled transfer functions of the modal integrator loop, its stability and margins.

The loop of :mod:`soapy_pwfs.loop` with :class:`~soapy_pwfs.control.integrator.Integrator`,
one mode, frame ``k``:

- residual ``r_k = phi_k - a_k`` (``phi``: turbulence, ``a_k``: command applied at frame k);
- measurement ``m_k = OG r_k + n_k`` (OG: optical gain of the modal estimate);
- integrator ``a_{k+d} = (1 - leak) a_{k+d-1} + g m_k`` (``d = control.delay_frames``).

With ``z^-1`` one frame of delay and ``G = g OG`` the *effective* gain, the open loop is

    L(z) = G z^-d / (1 - (1 - leak) z^-1)

and, writing ``P(z) = 1 - (1 - leak) z^-1 + G z^-d``,

- rejection ``E = 1 / (1 + L) = (1 - (1 - leak) z^-1) / P``: turbulence -> residual;
- closed loop ``H = L / (1 + L) = G z^-d / P`` (``E + H = 1``);
- noise ``N = -H / OG``: measurement noise (nm, modal estimate) -> residual.

Every function depends on ``g`` and ``OG`` only through ``G``. The characteristic
polynomial ``z^d - (1 - leak) z^(d-1) + G`` has its roots inside the unit circle for
``0 < G < 2 - leak`` at ``d = 1`` (pole ``z = 1 - leak - G``) and ``0 < G < 1`` at
``d = 2``, leak 0 (Jury: ``|G| < 1``).

Margin. The limit on the gain is a **modulus margin**, ``min_f |1 + L(f)|`` (the
distance of the Nyquist locus to -1, the inverse of the peak of ``|E|``): a margin
``m`` bounds the amplification of the disturbance at every frequency to ``1 / m`` and
implies a gain margin of at least ``1 / (1 - m)`` and a phase margin of at least
``2 arcsin(m / 2)``, so one number covers an error of the optical gain (it scales
``G``) and of the delay (it turns the phase). A gain margin alone says nothing about
the resonance near the limit that amplifies the noise. ``m = 0.5`` (peak ``|E| <= 2``,
gain margin >= 2, phase margin >= 29 deg) is the default: at ``d = 1`` it allows
``G <= 1`` (``min |1 + L| = 1 - G / 2`` at Nyquist).
"""

from __future__ import annotations

import functools
import math

import numpy as np

#: Modulus margin of the default gain limit (peak rejection |E| <= 2).
DEFAULT_MODULUS_MARGIN = 0.5
#: Frequencies (cycles per frame, on [0, 0.5]) of the margin and noise-gain sums.
_FINE_POINTS = 4097


def z_inverse(freqs_hz: np.ndarray, frame_rate_hz: float) -> np.ndarray:
    """``exp(-2 pi i f / f_s)``: one frame of delay at each frequency."""
    return np.exp(-2j * np.pi * np.asarray(freqs_hz, dtype=float) / float(frame_rate_hz))


def _poles_polynomial(zi: np.ndarray, gain: np.ndarray, delay_frames: int, leak: float):
    return 1.0 - (1.0 - leak) * zi + gain * zi**delay_frames


def open_loop(
    freqs_hz: np.ndarray,
    effective_gain: float | np.ndarray,
    *,
    frame_rate_hz: float,
    delay_frames: int = 1,
    leak: float = 0.0,
) -> np.ndarray:
    """Open-loop transfer ``L = G z^-d / (1 - (1 - leak) z^-1)`` (complex, broadcast).

    Parameters
    ----------
    freqs_hz : numpy.ndarray
        Frequencies, Hz (broadcast against ``effective_gain``).
    effective_gain : float or numpy.ndarray
        ``G = g OG``: integrator gain times optical gain.
    frame_rate_hz : float
        Loop frame rate, Hz.
    delay_frames : int
        ``control.delay_frames`` (1: a measurement acts from the next frame).
    leak : float
        Integrator leak.
    """
    zi = z_inverse(freqs_hz, frame_rate_hz)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.asarray(effective_gain) * zi**delay_frames / (1.0 - (1.0 - leak) * zi)


def rejection(
    freqs_hz: np.ndarray,
    effective_gain: float | np.ndarray,
    *,
    frame_rate_hz: float,
    delay_frames: int = 1,
    leak: float = 0.0,
) -> np.ndarray:
    """Rejection ``E = 1 / (1 + L)``: turbulence -> residual (complex, broadcast)."""
    zi = z_inverse(freqs_hz, frame_rate_hz)
    g = np.asarray(effective_gain)
    return (1.0 - (1.0 - leak) * zi) / _poles_polynomial(zi, g, delay_frames, leak)


def closed_loop(
    freqs_hz: np.ndarray,
    effective_gain: float | np.ndarray,
    *,
    frame_rate_hz: float,
    delay_frames: int = 1,
    leak: float = 0.0,
) -> np.ndarray:
    """Closed loop ``H = L / (1 + L) = 1 - E`` (complex, broadcast)."""
    zi = z_inverse(freqs_hz, frame_rate_hz)
    g = np.asarray(effective_gain)
    return g * zi**delay_frames / _poles_polynomial(zi, g, delay_frames, leak)


def noise_transfer(
    freqs_hz: np.ndarray,
    effective_gain: float | np.ndarray,
    *,
    frame_rate_hz: float,
    optical_gain: float | np.ndarray = 1.0,
    delay_frames: int = 1,
    leak: float = 0.0,
) -> np.ndarray:
    """Noise transfer ``N = -H / OG``: measurement noise (nm) -> residual (nm)."""
    h = closed_loop(
        freqs_hz,
        effective_gain,
        frame_rate_hz=frame_rate_hz,
        delay_frames=delay_frames,
        leak=leak,
    )
    return -h / np.asarray(optical_gain)


def characteristic_roots(effective_gain: float, delay_frames: int = 1, leak: float = 0.0):
    """Closed-loop poles: roots of ``z^d - (1 - leak) z^(d-1) + G``."""
    coefficients = np.zeros(int(delay_frames) + 1)
    coefficients[0] = 1.0
    coefficients[1] -= 1.0 - leak
    coefficients[-1] += effective_gain
    return np.roots(coefficients)


def is_stable(effective_gain: float, delay_frames: int = 1, leak: float = 0.0) -> bool:
    """True when every closed-loop pole lies strictly inside the unit circle."""
    return bool(np.max(np.abs(characteristic_roots(effective_gain, delay_frames, leak))) < 1.0)


def stability_limit(delay_frames: int = 1, leak: float = 0.0) -> float:
    """Largest effective gain ``G`` of a stable loop (the loop is stable on (0, limit)).

    ``2 - leak`` at one frame of delay, 1 at two frames without leak; bisection on the
    pole radius otherwise.
    """
    if int(delay_frames) == 1:
        return 2.0 - leak
    low, high = 0.0, 2.0
    for _ in range(60):
        middle = 0.5 * (low + high)
        if is_stable(middle, delay_frames, leak):
            low = middle
        else:
            high = middle
    return low


def _fine_zi() -> np.ndarray:
    return np.exp(-2j * np.pi * np.linspace(0.0, 0.5, _FINE_POINTS))


def modulus_margin(
    effective_gain: float | np.ndarray, delay_frames: int = 1, leak: float = 0.0
) -> np.ndarray:
    """``min_f |1 + L(f)|`` over [0, f_s / 2] (0 for an unstable loop); broadcast over G."""
    zi = _fine_zi()[1:]  # at f = 0, |1 + L| is infinite without leak
    g = np.asarray(effective_gain, dtype=float)
    one_plus_l = _poles_polynomial(zi, g[..., None], delay_frames, leak) / (1.0 - (1.0 - leak) * zi)
    margin = np.min(np.abs(one_plus_l), axis=-1)
    stable = np.vectorize(lambda x: is_stable(x, delay_frames, leak))(g)
    return np.where(stable, margin, 0.0)


@functools.lru_cache(maxsize=64)
def gain_limit(
    modulus_margin_min: float = DEFAULT_MODULUS_MARGIN, delay_frames: int = 1, leak: float = 0.0
) -> float:
    """Largest effective gain whose loop keeps ``min |1 + L| >= modulus_margin_min``.

    A scan from 0 finds the first gain below the margin, a bisection refines it (the
    margin need not be monotonic beyond it). Cached: a loop asks at every update.
    """
    if not 0.0 < modulus_margin_min < 1.0:
        raise ValueError(f"modulus margin must be in (0, 1) (got {modulus_margin_min})")
    top = stability_limit(delay_frames, leak)
    grid = np.linspace(0.0, top, 201)[1:]
    margins = modulus_margin(grid, delay_frames, leak)
    bad = np.flatnonzero(margins < modulus_margin_min)
    if not len(bad):
        return float(top)
    high = float(grid[bad[0]])
    low = float(grid[bad[0] - 1]) if bad[0] > 0 else 0.0
    for _ in range(50):
        middle = 0.5 * (low + high)
        if modulus_margin(middle, delay_frames, leak) >= modulus_margin_min:
            low = middle
        else:
            high = middle
    return low


def implied_margins(modulus_margin_min: float) -> dict[str, float]:
    """Gain margin (factor) and phase margin (deg) a modulus margin guarantees."""
    m = float(modulus_margin_min)
    return {
        "gain_margin": 1.0 / (1.0 - m),
        "phase_margin_deg": math.degrees(2.0 * math.asin(m / 2.0)),
    }


def noise_gain(
    effective_gain: float | np.ndarray, delay_frames: int = 1, leak: float = 0.0
) -> np.ndarray:
    """``sum_k h_k^2 = 2 / f_s * integral_0^{f_s/2} |H|^2 df``: residual variance per unit
    white noise variance in the estimate's own units (pseudo-open-loop units).

    ``G / (2 - G)`` at one frame of delay without leak. Trapezoid on the periodic
    integrand (exact to exponential order for a stable loop); broadcast over ``G``.
    """
    zi = _fine_zi()
    g = np.asarray(effective_gain, dtype=float)
    flat = g.reshape(-1)
    out = np.empty(flat.shape)
    weights = np.full(_FINE_POINTS, 1.0)
    weights[[0, -1]] = 0.5
    weights /= weights.sum()
    for start in range(0, len(flat), 256):  # bounded memory for long gain tables
        chunk = flat[start : start + 256, None]
        with np.errstate(divide="ignore", invalid="ignore"):  # G = 0 at f = 0: 0 / 0
            h = chunk * zi**delay_frames / _poles_polynomial(zi, chunk, delay_frames, leak)
        out[start : start + 256] = np.where(chunk[:, 0] == 0.0, 0.0, (np.abs(h) ** 2) @ weights)
    return out.reshape(g.shape)


class NoiseGainTable:
    """:func:`noise_gain` tabulated on [0, top] and interpolated (it is smooth in G).

    Parameters
    ----------
    top : float
        Largest effective gain looked up.
    delay_frames, leak :
        The loop's.
    points : int
        Table size (linear interpolation error ~ (top / points)^2).
    """

    def __init__(self, top: float, delay_frames: int = 1, leak: float = 0.0, points: int = 2049):
        self.gains = np.linspace(0.0, float(top), int(points))
        self.values = noise_gain(self.gains, delay_frames, leak)

    def __call__(self, effective_gain: np.ndarray) -> np.ndarray:
        """Noise gain at ``effective_gain`` (any shape)."""
        return np.interp(effective_gain, self.gains, self.values)
