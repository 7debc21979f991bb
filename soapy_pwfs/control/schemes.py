"""How the bands of a polychromatic sensor are combined into one measurement.

- ``single``: one band's slopes (PWFS_500 or PWFS_1700 of the paper).
- ``summed``: the paper's "CCD with no dispersion": band intensities are added before
  the slopes are computed, as an ideal broadband CCD behind an achromatic prism would.
- ``combined``: the paper's "combined wavelength": each band's slopes, concatenated,
  one joint SVD.
- ``weighted``: ``combined`` with each band's rows weighted by 1 / (its slope noise
  std), i.e. weighted least squares (the paper's suggested future work).
- ``mmse``: minimum-variance reconstructor with a KL prior and the same noise model.

A scheme only *reduces the detected frames* and says how to weight rows; calibration
and measurement run through the same reduction, so the interaction matrix always
matches what the loop measures.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from soapy_pwfs.errors import ParameterError

SCHEMES = ("single", "summed", "combined", "weighted", "mmse")


@dataclass(frozen=True)
class Scheme:
    """A band-combination scheme.

    Attributes
    ----------
    name : str
        One of :data:`SCHEMES`.
    band : int
        Band index used by ``single``.
    """

    name: str
    band: int = 0

    def reduce(self, frames: np.ndarray) -> np.ndarray:
        """(..., band, y, x) detected frames -> (..., band', y, x) frames to slope."""
        if self.name == "single":
            return frames[..., self.band : self.band + 1, :, :]
        if self.name == "summed":
            return frames.sum(axis=-3, keepdims=True)
        return frames

    @property
    def noise_weighted(self) -> bool:
        """True when the reconstructor weights rows by the slope noise."""
        return self.name in ("weighted", "mmse")


def make_scheme(name: str, band: int = 0, n_bands: int = 1) -> Scheme:
    """Validated :class:`Scheme`."""
    if name not in SCHEMES:
        raise ParameterError("scheme", f"must be one of {list(SCHEMES)} (got {name!r})")
    if name == "single" and not 0 <= band < n_bands:
        raise ParameterError("band", f"must be in [0, {n_bands - 1}] (got {band})")
    return Scheme(name, int(band))
