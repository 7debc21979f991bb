"""An MKID frame's mean events, split as their statistics differ (dead time, dark counts)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from soapy_pwfs.detectors.dead_time import bin_variance_factor


@dataclass(frozen=True)
class MeanEvents:
    """Mean events per bin of one frame, split as their statistics differ.

    ``photons``: detected photons per bin (dead time applied, dead pixels removed);
    ``false``: dark and hot-pixel counts per bin (Poisson, no dead time); ``fano``:
    each pixel's dead-time Fano factor, None without dead time.
    """

    registered: np.ndarray
    false: np.ndarray
    alive: np.ndarray
    fano: np.ndarray | None

    @property
    def photons(self) -> np.ndarray:
        return self.registered * self.alive

    @property
    def mean(self) -> np.ndarray:
        return (self.registered + self.false) * self.alive

    def variance(self) -> np.ndarray:
        """Each bin's count variance (Poisson without dead time)."""
        if self.fano is None:
            return self.mean
        return self.photons * bin_variance_factor(self.registered, self.fano) + (
            self.false * self.alive
        )


def bin_anticorrelation(photons: np.ndarray, fano: np.ndarray) -> np.ndarray:
    """``r sqrt((1 - F) / M)`` per bin (see :meth:`MKIDDetector.count_anticorrelation`)."""
    total = photons.sum(axis=0)
    scale = np.sqrt(np.divide(1.0 - fano, total, out=np.zeros_like(total), where=total > 0))
    return photons * scale[None]


def round_stochastically(values: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Whole numbers with the mean of ``values`` (floor, plus one with the remainder's
    probability)."""
    floor = np.floor(values)
    return (floor + (rng.random(values.shape) < values - floor)).astype(np.int64)
