"""A run that stops when its long-exposure Strehl is known well enough.

``loop.strehl_precision: E`` (> 0) stops a run once the standard error of its
long-exposure Strehl is at or below ``E``; ``loop.frames`` is then the most frames it
may take. The error comes from **batch means**: the frames after burn-in are cut into
batches of ``loop.precision_batch_frames``, each batch's own long-exposure Strehl is
one value, and the error of their mean is ``sd / sqrt(B)`` inflated by the AR(1)
factor ``sqrt((1 + r) / (1 - r))`` of the batches' lag-1 correlation ``r`` (0 when
negative). Frozen-flow turbulence makes successive frames correlated for about
``D / v`` (tens to hundreds of frames): a batch must be longer than that, which the
lag-1 correlation checks; the rule does not stop while ``r >= MAX_LAG1`` or before
``MIN_BATCHES`` batches.

The per-batch Strehls are kept in the result, so two runs of the same seed and batch
length give a *paired* error (:func:`paired_standard_error`): the difference of two
configurations over the same atmosphere, without the atmosphere's variance.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

#: Fewest batches before the rule may stop (the error of an error from B batches is
#: about 1 / sqrt(2 (B - 1)): 24 % at 10).
MIN_BATCHES = 10
#: The batches' lag-1 correlation at or above which they are too short to stop on.
MAX_LAG1 = 0.5


@dataclass(frozen=True)
class BatchError:
    """The batch-means error of a mean.

    Attributes
    ----------
    mean : float
        Mean of the batch values.
    standard_error : float
        ``sd / sqrt(B)`` times the AR(1) inflation (NaN with fewer than 2 batches).
    lag1 : float
        Lag-1 autocorrelation of the batch values (NaN with fewer than 3).
    batches : int
        B.
    """

    mean: float
    standard_error: float
    lag1: float
    batches: int

    def settles(self, target: float) -> bool:
        """True when the error is at or below ``target`` and the batches are enough
        and long enough to trust it."""
        return (
            self.batches >= MIN_BATCHES
            and math.isfinite(self.lag1)
            and self.lag1 < MAX_LAG1
            and self.standard_error <= target
        )


def batch_means_error(values: Sequence[float]) -> BatchError:
    """Batch-means standard error of the mean of ``values`` (one value per batch).

    Parameters
    ----------
    values : sequence of float
        Each batch's statistic (its mean, or its long-exposure Strehl).

    Returns
    -------
    BatchError
        For an AR(1) series of coefficient ``phi`` and batches much longer than its
        correlation time, ``standard_error`` tends to the closed form
        ``sigma / sqrt(n) sqrt((1 + phi) / (1 - phi))`` of the series mean
        (``tests/test_precision.py``).
    """
    x = np.asarray(values, dtype=float)
    b = x.size
    if b < 2:
        return BatchError(float(x.mean()) if b else math.nan, math.nan, math.nan, b)
    sd = float(np.std(x, ddof=1))
    lag1 = math.nan
    if b >= 3 and sd > 0:
        d = x - x.mean()
        lag1 = float(np.dot(d[:-1], d[1:]) / np.dot(d, d))
    inflation = 1.0
    if math.isfinite(lag1) and 0.0 < lag1 < 1.0:
        inflation = math.sqrt((1.0 + lag1) / (1.0 - lag1))
    return BatchError(float(x.mean()), sd / math.sqrt(b) * inflation, lag1, b)


def paired_standard_error(a: Sequence[float], b: Sequence[float]) -> BatchError:
    """Batch-means error of the mean difference of two runs' batch values, batch by
    batch (the same seed and batch length: the same atmosphere in each batch)."""
    x, y = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    n = min(x.size, y.size)
    return batch_means_error(x[:n] - y[:n])


def crossing_frames(
    diameter_m: float, wind_speeds_m_s: Sequence[float], frame_rate_hz: float
) -> int:
    """Frames the fastest layer takes to cross the pupil (``D / v``): the default batch
    length (100 frames for still air)."""
    fastest = max((float(v) for v in wind_speeds_m_s), default=0.0)
    if fastest <= 0.0:
        return 100
    return max(1, math.ceil(diameter_m / fastest * frame_rate_hz))


class StrehlPrecision:
    """The stopping rule of one run: each batch's long-exposure Strehl from the science
    camera's running sum, and whether their error has reached the target.

    Parameters
    ----------
    science : ScienceCamera
        Its ``long_exposure_sum`` / ``long_frames`` after burn-in (read at batch ends).
    burn_in : int
        Frames before the long exposure starts.
    batch_frames : int
        Frames per batch.
    target : float
        Standard error of the long-exposure Strehl at which the run stops.
    """

    def __init__(self, science, burn_in: int, batch_frames: int, target: float) -> None:
        self.science = science
        self.burn_in = int(burn_in)
        self.batch_frames = int(batch_frames)
        self.target = float(target)
        self.batch_strehls: list[float] = []
        self._last_sum: np.ndarray | None = None
        self._last_frames = 0
        self.reached = False

    def __call__(self, k: int) -> bool:
        """After frame ``k`` (0-based): True when the run may stop."""
        done = k + 1 - self.burn_in
        if done <= 0 or done % self.batch_frames:
            return False
        sci = self.science
        total, frames = sci.long_exposure_sum, sci.long_frames
        if self._last_sum is None:
            batch_sum, batch_n = total, frames
        else:
            batch_sum, batch_n = total - self._last_sum, frames - self._last_frames
        self.batch_strehls.append(sci.strehl_of_sum(batch_sum, batch_n))
        self._last_sum, self._last_frames = total.copy(), frames
        self.reached = self.error().settles(self.target)
        return self.reached

    def error(self) -> BatchError:
        """The batch-means error of the batches so far."""
        return batch_means_error(self.batch_strehls)

    def summary(self) -> dict:
        """For ``summary.json``: the target, whether it was reached, the error, the
        batches (so that two runs of one seed give a paired error)."""
        err = self.error()
        return {
            "target_standard_error": self.target,
            "reached": self.reached,
            "standard_error": None if math.isnan(err.standard_error) else err.standard_error,
            "batch_mean_strehl": None if math.isnan(err.mean) else err.mean,
            "lag1": None if math.isnan(err.lag1) else err.lag1,
            "batch_frames": self.batch_frames,
            "batch_strehls": list(self.batch_strehls),
        }
