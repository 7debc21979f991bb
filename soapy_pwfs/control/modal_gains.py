"""Per-mode integrator gains that minimise the residual variance (Gendron & Lena 1994).

From closed-loop telemetry: the pseudo-open-loop (POL) sequence of each mode
(:mod:`~soapy_pwfs.control.pseudo_open_loop`), its prewhitened temporal PSD
(:mod:`~soapy_pwfs.control.temporal_psd`), a white noise floor, and then per mode the
effective gain ``G = g OG`` minimising

    J(G) = integral |E(G)|^2 S_turb df + integral |H(G)|^2 S_noise df

through the sampled loop transfer functions (:mod:`~soapy_pwfs.control.loop_transfer`),
with ``S_turb = S_pol - S_noise`` and ``S_noise = s`` white in POL units (measurement
noise variance / OG^2). The integrator gain is ``g = G / OG``.

The noise floor hardly matters for the gain. ``|H|^2 - |E|^2 = 1 - 2 Re E`` and the mean
of ``Re E`` over frequency is the rejection's impulse response at lag 0, which is 1 for
any loop with at least one frame of delay, so

    J(G) = integral |E(G)|^2 S_pol df - sigma_noise^2 :

the optimum gain minimises the variance of the POL filtered by the rejection (the
closed-loop measurement, CLOSE's criterion), whatever the white noise level. The floor
only splits J into servo and noise (the error budget) and enters the gain through the
window's second-order correction. The optimiser reads it on the POL plateau (measured
in the units the cost uses, so it carries the true optical gain, hot pixels, dark
counts); a model value (the detector's photon noise through the reconstructor) can be
passed instead (``noise_floor="model"``), and is the one the error budget prefers.

Search: a common grid of effective gains (log-spaced, bounded per mode by
``min_gain * OG`` and ``min(max_gain * OG, gain_limit(modulus_margin))``), one matrix
product for all modes, then a vectorised golden-section search in the grid bracket of
each mode's minimum: the gain is found to ``tolerance`` (relative), far below 2 %.

Several bands kept apart (combined, weighted, mmse): the integrator acts on one modal
estimate, a fixed linear combination ``m = sum_b w_b m_b`` of the bands' estimates,
whose optical gain is ``sum_b w_b OG_b``; the optimiser tunes that estimate's gain with
that effective OG. The weights themselves are part of the optimum: for independent
white band noises of variance ``v_b`` the residual at a given loop gain is smallest for
``w_b ~ OG_b / v_b`` (:func:`optimal_band_weights`), independently of the turbulence
and of the gain (the two separate), which the fixed schemes do not use when the bands'
optical gains differ.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from soapy_pwfs.control.loop_transfer import (
    DEFAULT_MODULUS_MARGIN,
    NoiseGainTable,
    gain_limit,
)
from soapy_pwfs.control.pseudo_open_loop import pseudo_open_loop
from soapy_pwfs.control.temporal_psd import (
    DEFAULT_PLATEAU_FROM,
    DEFAULT_SEGMENT_FRAMES,
    ModalSpectra,
    modal_spectra,
)

NOISE_FLOORS = ("plateau", "model", "max")
#: Lowest integrator gain the search considers: a mode left at a tiny gain still has
#: its bootstrap command bled away (time constant 1 / (g OG) frames).
DEFAULT_MIN_GAIN = 0.01
#: Grid points of the first stage of the search.
GRID_POINTS = 48
#: Relative width at which the golden-section search stops.
DEFAULT_TOLERANCE = 1e-4
_GOLDEN = (np.sqrt(5.0) - 1.0) / 2.0


@dataclass(frozen=True)
class GainSolution:
    """Optimised gains of a set of modes and the cost terms at them.

    Attributes
    ----------
    gains : numpy.ndarray
        (modes,) integrator gains ``g``.
    effective_gains : numpy.ndarray
        (modes,) ``G = g OG``.
    servo_nm2, noise_nm2 : numpy.ndarray
        (modes,) predicted residual variance from turbulence and from white noise.
    noise_density : numpy.ndarray
        (modes,) the white POL density used, nm^2/Hz (one-sided).
    at_upper_bound, at_lower_bound : numpy.ndarray
        (modes,) bool: the minimum sits on the margin (or ``max_gain``) / ``min_gain``.
    """

    gains: np.ndarray
    effective_gains: np.ndarray
    servo_nm2: np.ndarray
    noise_nm2: np.ndarray
    noise_density: np.ndarray
    at_upper_bound: np.ndarray
    at_lower_bound: np.ndarray


def model_noise_density(
    noise_variance_nm2: float | np.ndarray, optical_gains: float | np.ndarray, frame_rate_hz: float
) -> np.ndarray:
    """One-sided POL density (nm^2/Hz) of white measurement noise of variance
    ``noise_variance_nm2`` (modal estimate, nm^2): ``2 v / (f_s OG^2)``."""
    og = np.asarray(optical_gains, dtype=float)
    return 2.0 * np.asarray(noise_variance_nm2, dtype=float) / (frame_rate_hz * og * og)


def noise_density(
    spectra: ModalSpectra,
    optical_gains: float | np.ndarray = 1.0,
    noise_variance_nm2: float | np.ndarray | None = None,
    floor: str = "plateau",
    plateau_from: float = DEFAULT_PLATEAU_FROM,
) -> np.ndarray:
    """The white POL noise density per mode (nm^2/Hz), from the plateau or the model.

    Parameters
    ----------
    spectra : ModalSpectra
        POL spectra.
    optical_gains : float or numpy.ndarray
        OG of the modal estimate (converts the model's variance to POL units).
    noise_variance_nm2 : float or numpy.ndarray, optional
        Model noise variance of the modal estimate (nm^2); required by ``model``/``max``.
    floor : str
        ``plateau`` (the POL PSD above ``plateau_from`` of Nyquist), ``model``, or
        ``max`` (the larger: the plateau when it sees more than the model knows of).
    """
    if floor not in NOISE_FLOORS:
        raise ValueError(f"noise floor must be one of {NOISE_FLOORS} (got {floor!r})")
    n_modes = spectra.difference_psd.shape[0]
    plateau = spectra.plateau(plateau_from)
    if floor == "plateau":
        return plateau
    if noise_variance_nm2 is None:
        raise ValueError(f"noise floor {floor!r} needs noise_variance_nm2 (the model)")
    model = np.broadcast_to(
        model_noise_density(noise_variance_nm2, optical_gains, spectra.frame_rate_hz),
        (n_modes,),
    )
    return model.copy() if floor == "model" else np.maximum(model, plateau)


def servo_weights(
    zi: np.ndarray, gains: np.ndarray, delay_frames: int, leak: float, spectra_leak: float
) -> np.ndarray:
    """Weights (..., n_f) of prewhitened spectra giving ``|E|^2 S``, for gains (..., 1).

    ``|1 - (1 - leak) z^-1|^2 / (|1 - (1 - spectra_leak) z^-1|^2 |P|^2)``: ``1 / |P|^2``
    when the spectra were prewhitened with the loop's own leak (finite everywhere).
    """
    poles = np.abs(1.0 - (1.0 - leak) * zi + gains * zi**delay_frames) ** 2
    if spectra_leak == leak:
        return 1.0 / poles
    if spectra_leak == 0.0:
        raise ValueError(
            f"spectra prewhitened by first differences cannot give a leaky loop's "
            f"rejection at f = 0: compute them with leak={leak}"
        )
    numerator = np.abs(1.0 - (1.0 - leak) * zi) ** 2
    return numerator / (np.abs(1.0 - (1.0 - spectra_leak) * zi) ** 2 * poles)


class _Cost:
    """Residual variance per mode at any effective gains, for fixed spectra and floor."""

    def __init__(
        self,
        spectra: ModalSpectra,
        density: np.ndarray,
        delay_frames: int,
        leak: float,
        noise_table: NoiseGainTable,
    ) -> None:
        self.zi = np.exp(-2j * np.pi * spectra.freqs_hz / spectra.frame_rate_hz)
        self.weights = spectra.weights_hz
        # turbulence part of the differenced spectra (can be < 0 bin by bin: statistics)
        self.turbulence = spectra.difference_psd - density[:, None] * spectra.white_response
        self.noise_variance = density * 0.5 * spectra.frame_rate_hz  # POL units, nm^2
        self.delay, self.leak = int(delay_frames), float(leak)
        self.spectra_leak = spectra.leak
        self.noise_table = noise_table

    def grid(self, gains: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(servo, noise) (n_gains, modes) on a common gain grid."""
        w = servo_weights(self.zi, gains[:, None], self.delay, self.leak, self.spectra_leak)
        servo = (w * self.weights) @ self.turbulence.T
        noise = np.outer(self.noise_table(gains), self.noise_variance)
        return servo, noise

    def at(self, gains: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(servo, noise) (modes,) at one gain per mode."""
        w = servo_weights(self.zi, gains[:, None], self.delay, self.leak, self.spectra_leak)
        servo = np.einsum("mk,k,mk->m", w, self.weights, self.turbulence)
        return servo, self.noise_table(gains) * self.noise_variance

    def total(self, gains: np.ndarray) -> np.ndarray:
        servo, noise = self.at(gains)
        return servo + noise


def optimal_gains(
    spectra: ModalSpectra,
    *,
    delay_frames: int = 1,
    leak: float = 0.0,
    optical_gains: float | np.ndarray = 1.0,
    noise_variance_nm2: float | np.ndarray | None = None,
    noise_floor: str = "plateau",
    min_gain: float = DEFAULT_MIN_GAIN,
    max_gain: float | None = None,
    modulus_margin: float = DEFAULT_MODULUS_MARGIN,
    tolerance: float = DEFAULT_TOLERANCE,
    grid_points: int = GRID_POINTS,
    noise_table: NoiseGainTable | None = None,
) -> GainSolution:
    """Integrator gain per mode minimising the residual variance (module docstring).

    Parameters
    ----------
    spectra : ModalSpectra
        Prewhitened POL spectra (:func:`~soapy_pwfs.control.temporal_psd.modal_spectra`).
    delay_frames, leak :
        The loop's.
    optical_gains : float or numpy.ndarray
        OG of the modal estimate the integrator receives, scalar or (modes,).
    noise_variance_nm2 : float or numpy.ndarray, optional
        Model noise variance of the modal estimate (nm^2) for ``noise_floor`` ``model``
        or ``max``.
    noise_floor : str
        See :func:`noise_density`.
    min_gain : float
        Lowest integrator gain.
    max_gain : float, optional
        Highest integrator gain (None: only the margin limits it).
    modulus_margin : float
        ``min |1 + L|`` every mode keeps (:func:`~soapy_pwfs.control.loop_transfer.gain_limit`).
    tolerance : float
        Relative accuracy of the effective gain.
    grid_points : int
        First-stage grid.
    noise_table : NoiseGainTable, optional
        Reused between calls with the same loop (it costs ~10 ms to make).
    """
    n_modes = spectra.difference_psd.shape[0]
    og = np.broadcast_to(np.asarray(optical_gains, dtype=float), (n_modes,))
    if np.any(og <= 0):
        raise ValueError("optical gains must be > 0")
    limit = gain_limit(modulus_margin, delay_frames, leak)
    low = np.minimum(min_gain * og, limit)
    high = np.full(n_modes, limit) if max_gain is None else np.minimum(max_gain * og, limit)
    high = np.maximum(high, low)
    table = noise_table if noise_table is not None else NoiseGainTable(limit, delay_frames, leak)
    density = noise_density(spectra, og, noise_variance_nm2, noise_floor)
    cost = _Cost(spectra, density, delay_frames, leak, table)

    grid = np.geomspace(max(low.min(), 1e-6), high.max(), int(grid_points))
    servo, noise = cost.grid(grid)
    total = servo + noise
    inside = (grid[:, None] >= low[None, :]) & (grid[:, None] <= high[None, :])
    best = np.argmin(np.where(inside, total, np.inf), axis=0)
    has_point = inside.any(axis=0)
    below = grid[np.clip(best - 1, 0, None)]
    above = grid[np.clip(best + 1, None, len(grid) - 1)]
    a = np.where(has_point & (best > 0), np.maximum(low, below), low)
    b = np.where(has_point & (best < len(grid) - 1), np.minimum(high, above), high)
    # the bracket's end at a bound is a candidate too: the edge grid point may be inside
    a = np.where(has_point & (grid[best] <= low * (1 + 1e-12)), low, a)
    b = np.where(has_point & (grid[best] >= high * (1 - 1e-12)), high, b)

    x1 = b - _GOLDEN * (b - a)
    x2 = a + _GOLDEN * (b - a)
    f1, f2 = cost.total(x1), cost.total(x2)
    while np.any(b - a > tolerance * b):
        left = f1 < f2  # minimum in [a, x2]
        b = np.where(left, x2, b)
        a = np.where(left, a, x1)
        x2_new = np.where(left, x1, a + _GOLDEN * (b - a))
        x1_new = np.where(left, b - _GOLDEN * (b - a), x2)
        evaluate = np.where(left, x1_new, x2_new)
        f_new = cost.total(evaluate)
        f1, f2 = np.where(left, f_new, f2), np.where(left, f1, f_new)
        x1, x2 = x1_new, x2_new
    candidates = np.stack([0.5 * (a + b), low, high])
    values = np.stack([cost.total(c) for c in candidates])
    chosen = candidates[np.argmin(values, axis=0), np.arange(n_modes)]
    servo_at, noise_at = cost.at(chosen)
    return GainSolution(
        gains=chosen / og,
        effective_gains=chosen,
        servo_nm2=servo_at,
        noise_nm2=noise_at,
        noise_density=density,
        at_upper_bound=chosen >= high * (1 - 10 * tolerance),
        at_lower_bound=chosen <= low * (1 + 10 * tolerance),
    )


def optimal_band_weights(optical_gains: np.ndarray, noise_variances_nm2: np.ndarray) -> np.ndarray:
    """Weights of the bands' modal estimates that minimise the combined estimate's noise
    at unit optical gain: ``w_b = (OG_b / v_b) / sum_c (OG_c^2 / v_c)``.

    Parameters
    ----------
    optical_gains : numpy.ndarray
        (bands, modes) OG of each band's own estimate.
    noise_variances_nm2 : numpy.ndarray
        (bands, modes) noise variance of each band's own estimate (independent bands).

    Returns
    -------
    numpy.ndarray
        (bands, modes), with ``sum_b w_b OG_b = 1`` (the combination is gain-unbiased).
    """
    og = np.asarray(optical_gains, dtype=float)
    v = np.asarray(noise_variances_nm2, dtype=float)
    return (og / v) / np.sum(og * og / v, axis=0)


def combination_optical_gain(weights: np.ndarray, optical_gains: np.ndarray) -> np.ndarray:
    """(modes,) OG of the combined estimate ``sum_b w_b m_b``: ``sum_b w_b OG_b``."""
    return np.sum(np.asarray(weights) * np.asarray(optical_gains), axis=0)


def combination_noise_variance(weights: np.ndarray, noise_variances_nm2: np.ndarray):
    """(modes,) noise variance of ``sum_b w_b m_b`` for independent band noises."""
    w = np.asarray(weights, dtype=float)
    return np.sum(w * w * np.asarray(noise_variances_nm2), axis=0)


class ModalGainOptimizer:
    """On-line modal gains: a bootstrap at a safe gain, then an update every
    ``update_frames`` frames from the telemetry of the last window.

    The loop calls :meth:`observe` every frame with the frame's modal estimate and the
    command applied at that frame (``integrator.commands`` before ``step``), then uses
    :attr:`gains` for that frame's step. A ring buffer keeps the last
    ``window_frames`` frames (two row copies per frame).

    Parameters
    ----------
    n_modes : int
        Controlled modes.
    delay_frames, leak :
        The integrator's (``control.delay_frames``, ``control.leak``).
    bootstrap_gain : float
        Integrator gain of every mode until the first update (``control.gain``).
    bootstrap_frames : int
        Frames before the first update (``control.gain_bootstrap_frames``).
    update_frames : int
        Frames between updates (``control.gain_update_frames``).
    window_frames : int, optional
        Telemetry frames an update reads (default ``update_frames``).
    settle_frames : int, optional
        Frames at the start not used (the loop closing from a flat mirror, where the
        sensor is least linear); default ``bootstrap_frames // 4``.
    modulus_margin : float
        ``control.gain_modulus_margin``.
    min_gain, max_gain :
        Bounds of the integrator gain.
    optical_gains : float or numpy.ndarray
        OG of the modal estimate (update with :meth:`set_optical_gains`).
    noise_variance_nm2 : numpy.ndarray, optional
        Model noise variance of the modal estimate (:meth:`set_noise_variance`).
    noise_floor : str
        See :func:`noise_density`.
    segment_frames : int
        Welch segment.
    mode_pooling : int
        Neighbouring modes on each side whose spectra are averaged (0: none;
        ``control.gain_mode_pooling``). Per-mode spectra of a few hundred frames are
        noisy enough to send single modes to the gain bounds: on ``conf/pwfs_1700.yaml``
        at magnitude 13.5 (600 frames, update at frame 199) pooling 5 gave long-exposure
        Strehl 0.800, none 0.755.
    """

    def __init__(
        self,
        n_modes: int,
        delay_frames: int = 1,
        leak: float = 0.0,
        bootstrap_gain: float = 0.6,
        bootstrap_frames: int = 200,
        update_frames: int = 400,
        window_frames: int | None = None,
        settle_frames: int | None = None,
        modulus_margin: float = DEFAULT_MODULUS_MARGIN,
        min_gain: float = DEFAULT_MIN_GAIN,
        max_gain: float | None = None,
        optical_gains: float | np.ndarray = 1.0,
        noise_variance_nm2: np.ndarray | None = None,
        noise_floor: str = "plateau",
        segment_frames: int = DEFAULT_SEGMENT_FRAMES,
        mode_pooling: int = 5,
    ) -> None:
        self.n_modes = int(n_modes)
        self.delay_frames, self.leak = int(delay_frames), float(leak)
        self.bootstrap_frames = int(bootstrap_frames)
        self.update_frames = int(update_frames)
        self.window_frames = int(window_frames or update_frames)
        self.settle_frames = (
            self.bootstrap_frames // 4 if settle_frames is None else int(settle_frames)
        )
        if self.bootstrap_frames - self.settle_frames < 32:
            raise ValueError(
                f"bootstrap_frames ({bootstrap_frames}) leaves fewer than 32 frames after "
                f"the {self.settle_frames} settling frames for the first update"
            )
        if self.window_frames < 32 or self.update_frames < 1:
            raise ValueError("window_frames must be >= 32 and update_frames >= 1")
        self.modulus_margin = float(modulus_margin)
        self.min_gain, self.max_gain = float(min_gain), max_gain
        self.noise_floor = noise_floor
        self.segment_frames = int(segment_frames)
        self.mode_pooling = int(mode_pooling)
        self.limit = gain_limit(self.modulus_margin, self.delay_frames, self.leak)
        self._table = NoiseGainTable(self.limit, self.delay_frames, self.leak)
        self.optical_gains = np.broadcast_to(np.asarray(optical_gains, float), (n_modes,)).copy()
        self.noise_variance_nm2 = noise_variance_nm2
        #: (modes,) integrator gains for the current frame's step
        self.gains = np.full(self.n_modes, float(bootstrap_gain))
        #: (frame, gains) of every update (the frame whose step first uses them)
        self.updates: list[tuple[int, np.ndarray]] = []
        #: the last update's solution (cost terms, bounds)
        self.solution: GainSolution | None = None
        self._measured = np.zeros((self.window_frames, self.n_modes))
        self._commands = np.zeros((self.window_frames, self.n_modes))
        self._count = 0  # frames observed

    def set_optical_gains(self, optical_gains: float | np.ndarray) -> None:
        """OG of the modal estimate (e.g. from the on-line optical-gain estimate)."""
        self.optical_gains = np.broadcast_to(
            np.asarray(optical_gains, float), (self.n_modes,)
        ).copy()

    def set_noise_variance(self, noise_variance_nm2: np.ndarray | None) -> None:
        """Model noise variance of the modal estimate, nm^2 per mode."""
        self.noise_variance_nm2 = noise_variance_nm2

    def due(self, k: int) -> bool:
        """True when the observation of frame ``k`` triggers an update."""
        done = k + 1
        return (
            done >= self.bootstrap_frames
            and (done - self.bootstrap_frames) % (self.update_frames) == 0
        )

    def observe(
        self, k: int, measured_modes_nm: np.ndarray, applied_commands_nm: np.ndarray
    ) -> np.ndarray | None:
        """Record frame ``k``; return the new gains when this frame triggers an update.

        Frames must arrive in order from 0.
        """
        if k != self._count:
            raise ValueError(f"frame {k} observed after {self._count} frames: frames in order")
        row = k % self.window_frames
        self._measured[row] = measured_modes_nm
        self._commands[row] = applied_commands_nm
        self._count += 1
        if not self.due(k):
            return None
        self.update(k)
        return self.gains.copy()

    def window(self) -> tuple[np.ndarray, np.ndarray]:
        """(frames, modes) measured modes and applied commands of the current window,
        in frame order (settling frames left out)."""
        first = max(self._count - self.window_frames, self.settle_frames)
        index = np.arange(first, self._count) % self.window_frames
        return self._measured[index], self._commands[index]

    def update(self, k: int) -> GainSolution:
        """Optimise the gains on the current window (the frame ``k`` just observed)."""
        measured, commands = self.window()
        pol = pseudo_open_loop(measured, commands, self.optical_gains)
        spectra = modal_spectra(pol, 1.0, self.segment_frames, self.leak)
        spectra = spectra.pooled(self.mode_pooling)
        solution = optimal_gains(
            spectra,
            delay_frames=self.delay_frames,
            leak=self.leak,
            optical_gains=self.optical_gains,
            noise_variance_nm2=self.noise_variance_nm2,
            noise_floor=self.noise_floor,
            min_gain=self.min_gain,
            max_gain=self.max_gain,
            modulus_margin=self.modulus_margin,
            noise_table=self._table,
        )
        self.solution = solution
        self.gains = solution.gains.copy()
        self.updates.append((int(k), self.gains.copy()))
        return solution


def band_combination(
    band_modes_nm: Sequence[np.ndarray] | np.ndarray, weights: np.ndarray
) -> np.ndarray:
    """``sum_b w_b m_b``: (frames, modes) from (bands, frames, modes) and (bands, modes)."""
    m = np.asarray(band_modes_nm, dtype=float)
    return np.einsum("bkm,bm->km", m, np.asarray(weights, dtype=float))
