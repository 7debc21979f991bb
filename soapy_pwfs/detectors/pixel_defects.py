"""The static defects of an MKID array: dead and hot pixels, and its false counts.

A fraction of an MKID array's resonators cannot be read (dead pixels, the yield);
some working pixels are hot (an extra false-count rate); every working pixel has a
dark-count rate. The maps are drawn once, at construction, from their own generator,
so a detector's defects do not depend on the photons it has seen.

Rates in counts per second per pixel.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from soapy_pwfs.detectors.checks import check_non_negative_finite, check_rng

__all__ = ["PixelDefects"]


@dataclass(frozen=True, eq=False)
class PixelDefects:
    """Which pixels of an array work, which are hot, and the false-count rates.

    Compared by identity (the maps are arrays).

    Attributes
    ----------
    pixel_yield : float
        Probability that a pixel works, in (0, 1].
    hot_pixel_fraction : float
        Probability that a working pixel is hot, in [0, 1].
    hot_pixel_rate_hz : float
        Extra false-count rate on a hot pixel [counts / s].
    dark_count_rate_hz : float
        False-count rate on every working pixel [counts / s].
    alive_mask : numpy.ndarray
        ``(ny, nx)`` bool, False for dead pixels.
    hot_mask : numpy.ndarray
        ``(ny, nx)`` bool, True for hot pixels (always alive).
    """

    pixel_yield: float
    hot_pixel_fraction: float
    hot_pixel_rate_hz: float
    dark_count_rate_hz: float
    alive_mask: np.ndarray
    hot_mask: np.ndarray

    @classmethod
    def draw(
        cls,
        shape: tuple[int, int],
        pixel_yield: float,
        hot_pixel_fraction: float,
        hot_pixel_rate_hz: float,
        dark_count_rate_hz: float,
        rng: np.random.Generator | None,
    ) -> PixelDefects:
        """Check the rates and fractions and draw the dead and hot pixel maps.

        ``rng`` None: ``numpy.random.default_rng(0)``, so the maps are reproducible.
        """
        pixel_yield = float(pixel_yield)
        if not (0.0 < pixel_yield <= 1.0):
            raise ValueError(
                f"pixel_yield must be in (0, 1] (got {pixel_yield!r}); it is the fraction "
                "of working pixels, use 1 for a perfect array"
            )
        hot_pixel_fraction = float(hot_pixel_fraction)
        if not (0.0 <= hot_pixel_fraction <= 1.0):
            raise ValueError(f"hot_pixel_fraction must be in [0, 1] (got {hot_pixel_fraction!r})")
        hot_rate = check_non_negative_finite(hot_pixel_rate_hz, "hot_pixel_rate_hz")
        dark_rate = check_non_negative_finite(dark_count_rate_hz, "dark_count_rate_hz")
        map_rng = np.random.default_rng(0) if rng is None else check_rng(rng)
        alive = map_rng.random(shape) < pixel_yield
        hot = (map_rng.random(shape) < hot_pixel_fraction) & alive
        return cls(pixel_yield, hot_pixel_fraction, hot_rate, dark_rate, alive, hot)

    def false_rate_hz(self) -> np.ndarray:
        """Dark + hot-pixel count rate of each pixel as if it worked, ``(y, x)`` [counts / s]."""
        return self.dark_count_rate_hz + self.hot_pixel_rate_hz * self.hot_mask

    def false_counts_per_band(self, frame_time_s: float, n_bands: int) -> np.ndarray:
        """Mean dark + hot counts per pixel per band per frame [counts], ``(y, x)``: the
        false counts spread equally over the ``n_bands`` measured bins."""
        rate = self.false_rate_hz()
        return rate * frame_time_s / n_bands * self.alive_mask
