"""Temporal power spectral densities of modal sequences (Welch), the convention used by
the modal gain optimiser and the error budget.

Convention. Welch's method: Hann window (periodic), segments of ``segment_frames``
frames overlapping by half, no detrending, density scaling. The PSD returned is the
**smooth one-sided density** in nm^2/Hz on ``f_k = k f_s / N``, k = 0..N/2 (scipy halves
the bins at 0 and Nyquist; they are doubled back so that a white sequence of variance
``s^2`` reads ``2 s^2 / f_s`` in every bin). It integrates to the variance with the
trapezoid weights ``weights_hz`` (``f_s / N``, half at both ends, summing to f_s / 2):
``sum_k w_k S_k`` is exactly Welch's windowed mean square, the variance of a stationary
sequence.

Prewhitening. A pseudo-open-loop (POL) modal sequence is turbulence: its spectrum falls
by decades from 0 to a few tens of Hz, and the Hann window's leakage would carry that
low-frequency power into bins where the loop's rejection is no longer small. The
spectra the optimiser uses are therefore estimated on the prewhitened sequence
``y_k = x_k - c x_(k-1)``, ``c = 1 - leak`` (first differences for a pure integrator):
the numerator of the loop's rejection ``E = (1 - c z^-1) / P``, so the servo weight on
the prewhitened spectrum is ``1 / |P|^2``, finite and smooth at every frequency, f = 0
included (:class:`ModalSpectra`). For white noise of one-sided density ``s`` the
expected Welch estimate of ``y`` is exactly ``s Q_k``,
``Q_k = 1 + c^2 - 2 c rho cos(2 pi f_k / f_s)``, ``rho`` the window's lag-1
autocorrelation (``white_response``); that is what the noise floor is measured against.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from scipy import signal

#: Welch segment length of the optimiser and the budget (frames): 7.8 Hz at 1 kHz.
DEFAULT_SEGMENT_FRAMES = 128
WINDOW = "hann"
#: The noise plateau is read above this fraction of the Nyquist frequency.
DEFAULT_PLATEAU_FROM = 0.5


def segment_length(n_samples: int, segment_frames: int = DEFAULT_SEGMENT_FRAMES) -> int:
    """The segment used for ``n_samples``: ``segment_frames``, at most half the data
    (so at least three half-overlapping segments are averaged), even, >= 8."""
    n = min(int(segment_frames), int(n_samples) // 2)
    n -= n % 2
    if n < 8:
        raise ValueError(f"{n_samples} samples are too few for a temporal PSD (need >= 16)")
    return n


def quadrature_weights(segment: int, frame_rate_hz: float) -> np.ndarray:
    """Trapezoid weights (Hz) of the one-sided bins ``k = 0..segment/2``."""
    weights = np.full(segment // 2 + 1, frame_rate_hz / segment)
    weights[[0, -1]] *= 0.5
    return weights


def welch_psd(
    sequences: np.ndarray, frame_rate_hz: float, segment_frames: int = DEFAULT_SEGMENT_FRAMES
) -> tuple[np.ndarray, np.ndarray]:
    """Smooth one-sided PSD of each column of ``sequences`` (no prewhitening).

    Parameters
    ----------
    sequences : numpy.ndarray
        (frames,) or (frames, modes), nm.
    frame_rate_hz : float
        Sampling rate, Hz.
    segment_frames : int
        Welch segment (see :func:`segment_length`).

    Returns
    -------
    freqs_hz : numpy.ndarray
        (n_f,) with ``n_f = segment / 2 + 1``.
    psd : numpy.ndarray
        (modes, n_f) (or (n_f,) for one sequence), nm^2/Hz; ``psd @ weights`` is the
        variance.
    """
    x = np.asarray(sequences, dtype=float)
    one = x.ndim == 1
    x = x[:, None] if one else x
    n = segment_length(x.shape[0], segment_frames)
    freqs, psd = signal.welch(
        x,
        fs=frame_rate_hz,
        window=WINDOW,
        nperseg=n,
        noverlap=n // 2,
        detrend=False,
        scaling="density",
        axis=0,
    )
    psd = psd.T.copy()  # (modes, n_f)
    psd[:, [0, -1]] *= 2.0  # scipy's end bins are two-sided: back to the smooth density
    return freqs, (psd[0] if one else psd)


def white_prewhitened_response(
    segment: int, freqs_hz: np.ndarray, frame_rate_hz: float, coefficient: float = 1.0
) -> np.ndarray:
    """``Q_k``: expected Welch PSD of ``x_k - c x_(k-1)`` for a white ``x`` of unit
    one-sided density, through this window (exact)."""
    w = signal.get_window(WINDOW, segment)
    rho = float(np.dot(w[:-1], w[1:]) / np.dot(w, w))
    c = float(coefficient)
    return 1.0 + c * c - 2.0 * c * rho * np.cos(2.0 * np.pi * np.asarray(freqs_hz) / frame_rate_hz)


def prewhitening_filter(freqs_hz: np.ndarray, frame_rate_hz: float, coefficient: float = 1.0):
    """``|1 - c z^-1|^2`` at each frequency."""
    c = float(coefficient)
    return 1.0 + c * c - 2.0 * c * np.cos(2.0 * np.pi * np.asarray(freqs_hz) / frame_rate_hz)


@dataclass(frozen=True)
class ModalSpectra:
    """Prewhitened temporal spectra of modal sequences (module docstring).

    Attributes
    ----------
    freqs_hz : numpy.ndarray
        (n_f,) bin frequencies, Hz.
    weights_hz : numpy.ndarray
        (n_f,) quadrature weights, Hz (sum ``f_s / 2``).
    difference_psd : numpy.ndarray
        (modes, n_f) smooth one-sided PSD of the prewhitened sequences
        ``x_k - c x_(k-1)``, nm^2/Hz.
    low_power : numpy.ndarray
        (modes,) power below half the first bin, nm^2: the sequences' mean square less
        what the bins k >= 1 hold (>= 0). A leaky integrator leaves ``E(0) != 0`` of it,
        which the differences cannot show (at f = 0 they hold nothing).
    white_response : numpy.ndarray
        (n_f,) ``Q_k`` (:func:`white_prewhitened_response`).
    frame_rate_hz : float
    segment_frames : int
        The Welch segment used.
    n_frames : int
        Frames of the sequences.
    leak : float
        The prewhitening is ``1 - (1 - leak) z^-1`` (match the loop's leak).
    """

    freqs_hz: np.ndarray
    weights_hz: np.ndarray
    difference_psd: np.ndarray
    low_power: np.ndarray
    white_response: np.ndarray
    frame_rate_hz: float
    segment_frames: int
    n_frames: int
    leak: float = 0.0

    @property
    def difference_filter(self) -> np.ndarray:
        """``|1 - c z^-1|^2`` at each bin (``c = 1 - leak``)."""
        return prewhitening_filter(self.freqs_hz, self.frame_rate_hz, 1.0 - self.leak)

    def psd(self) -> np.ndarray:
        """(modes, n_f) the sequences' own PSD, nm^2/Hz: prewhitened / ``|1 - c z^-1|^2``;
        at f = 0 the power below half the first bin over that half bin."""
        out = np.empty_like(self.difference_psd)
        out[:, 1:] = self.difference_psd[:, 1:] / self.difference_filter[1:]
        out[:, 0] = self.low_power / self.weights_hz[0]
        return out

    def plateau(self, from_fraction: float = DEFAULT_PLATEAU_FROM) -> np.ndarray:
        """(modes,) white-noise density (nm^2/Hz) read on the high-frequency plateau:
        the mean of ``difference_psd / Q`` over ``f >= from_fraction * f_s / 2``."""
        band = self.freqs_hz >= from_fraction * 0.5 * self.frame_rate_hz
        return np.mean(self.difference_psd[:, band] / self.white_response[band], axis=1)

    def pooled(self, neighbours: int) -> ModalSpectra:
        """Spectra averaged over ``neighbours`` modes on each side (fewer at the ends):
        neighbouring KL modes have similar temporal statistics, and the average has
        less estimation noise."""
        if neighbours <= 0:
            return self
        return replace(
            self,
            difference_psd=_running_mean(self.difference_psd, neighbours),
            low_power=_running_mean(self.low_power[:, None], neighbours)[:, 0],
        )

    def select(self, modes: np.ndarray | slice) -> ModalSpectra:
        """The spectra of some modes."""
        return replace(
            self, difference_psd=self.difference_psd[modes], low_power=self.low_power[modes]
        )


def _running_mean(values: np.ndarray, half_width: int) -> np.ndarray:
    cumulative = np.vstack([np.zeros((1, values.shape[1])), np.cumsum(values, axis=0)])
    index = np.arange(values.shape[0])
    low = np.clip(index - half_width, 0, None)
    high = np.clip(index + half_width + 1, None, values.shape[0])
    return (cumulative[high] - cumulative[low]) / (high - low)[:, None]


def modal_spectra(
    sequences: np.ndarray,
    frame_rate_hz: float,
    segment_frames: int = DEFAULT_SEGMENT_FRAMES,
    leak: float = 0.0,
) -> ModalSpectra:
    """Prewhitened spectra of (frames, modes) sequences (nm), e.g. pseudo-open-loop modes.

    ``leak``: the loop's (prewhitening ``1 - (1 - leak) z^-1``). The prewhitened
    sequences have one sample fewer. The power below half the first bin is the mean
    square (about zero: a static offset is slow power too) less the bins above.
    """
    x = np.asarray(sequences, dtype=float)
    if x.ndim == 1:
        x = x[:, None]
    c = 1.0 - float(leak)
    n = segment_length(x.shape[0] - 1, segment_frames)
    freqs, prewhitened = welch_psd(x[1:] - c * x[:-1], frame_rate_hz, n)
    weights = quadrature_weights(n, frame_rate_hz)
    above = (prewhitened[:, 1:] / prewhitening_filter(freqs[1:], frame_rate_hz, c)) @ weights[1:]
    return ModalSpectra(
        freqs_hz=freqs,
        weights_hz=weights,
        difference_psd=prewhitened,
        low_power=np.maximum(np.mean(x * x, axis=0) - above, 0.0),
        white_response=white_prewhitened_response(n, freqs, frame_rate_hz, c),
        frame_rate_hz=float(frame_rate_hz),
        segment_frames=n,
        n_frames=x.shape[0],
        leak=float(leak),
    )
