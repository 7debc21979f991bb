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
spectra the optimiser uses are therefore estimated on **first differences**
``x_k - x_(k-1)`` (flat, no leakage problem); the loop's weights are divided by
``|1 - z^-1|^2`` instead (:class:`ModalSpectra`). For white noise of one-sided density
``s`` the expected Welch estimate of the differences is exactly ``s Q_k``,
``Q_k = 2 - 2 rho cos(2 pi f_k / f_s)``, ``rho`` the window's lag-1 autocorrelation
(``white_response``); that is what the noise floor is measured against.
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


def white_difference_response(segment: int, freqs_hz: np.ndarray, frame_rate_hz: float):
    """``Q_k``: expected Welch PSD of the first differences of a white sequence of unit
    one-sided density, through this window (exact)."""
    w = signal.get_window(WINDOW, segment)
    rho = float(np.dot(w[:-1], w[1:]) / np.dot(w, w))
    return 2.0 - 2.0 * rho * np.cos(2.0 * np.pi * np.asarray(freqs_hz) / frame_rate_hz)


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
        (modes, n_f) smooth one-sided PSD of the first differences, nm^2/Hz.
    dc_psd : numpy.ndarray
        (modes,) direct (not differenced) PSD at f = 0, nm^2/Hz: the only part a leaky
        integrator needs that the differences cannot give.
    white_response : numpy.ndarray
        (n_f,) ``Q_k`` (:func:`white_difference_response`).
    frame_rate_hz : float
    segment_frames : int
        The Welch segment used.
    n_frames : int
        Frames of the sequences.
    """

    freqs_hz: np.ndarray
    weights_hz: np.ndarray
    difference_psd: np.ndarray
    dc_psd: np.ndarray
    white_response: np.ndarray
    frame_rate_hz: float
    segment_frames: int
    n_frames: int

    @property
    def difference_filter(self) -> np.ndarray:
        """``|1 - z^-1|^2`` at each bin."""
        return 2.0 - 2.0 * np.cos(2.0 * np.pi * self.freqs_hz / self.frame_rate_hz)

    def psd(self) -> np.ndarray:
        """(modes, n_f) the sequences' own PSD, nm^2/Hz: differences / ``|1 - z^-1|^2``,
        the direct estimate at f = 0."""
        out = np.empty_like(self.difference_psd)
        out[:, 1:] = self.difference_psd[:, 1:] / self.difference_filter[1:]
        out[:, 0] = self.dc_psd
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
            dc_psd=_running_mean(self.dc_psd[:, None], neighbours)[:, 0],
        )

    def select(self, modes: np.ndarray | slice) -> ModalSpectra:
        """The spectra of some modes."""
        return replace(self, difference_psd=self.difference_psd[modes], dc_psd=self.dc_psd[modes])


def _running_mean(values: np.ndarray, half_width: int) -> np.ndarray:
    cumulative = np.vstack([np.zeros((1, values.shape[1])), np.cumsum(values, axis=0)])
    index = np.arange(values.shape[0])
    low = np.clip(index - half_width, 0, None)
    high = np.clip(index + half_width + 1, None, values.shape[0])
    return (cumulative[high] - cumulative[low]) / (high - low)[:, None]


def modal_spectra(
    sequences: np.ndarray, frame_rate_hz: float, segment_frames: int = DEFAULT_SEGMENT_FRAMES
) -> ModalSpectra:
    """Prewhitened spectra of (frames, modes) sequences (nm), e.g. pseudo-open-loop modes.

    The differences have one sample fewer than the sequences; the direct f = 0 bin uses
    the same segment.
    """
    x = np.asarray(sequences, dtype=float)
    if x.ndim == 1:
        x = x[:, None]
    n = segment_length(x.shape[0] - 1, segment_frames)
    freqs, diff_psd = welch_psd(np.diff(x, axis=0), frame_rate_hz, n)
    # the direct DC bin: mean-weighted windowed power near f = 0
    _, direct = welch_psd(x, frame_rate_hz, n)
    return ModalSpectra(
        freqs_hz=freqs,
        weights_hz=quadrature_weights(n, frame_rate_hz),
        difference_psd=diff_psd,
        dc_psd=direct[:, 0].copy(),
        white_response=white_difference_response(n, freqs, frame_rate_hz),
        frame_rate_hz=float(frame_rate_hz),
        segment_frames=n,
        n_frames=x.shape[0],
    )
