"""Band reductions: how the detected bands become the frames the slopes are made from.

- ``single``: one band's frames (PWFS_500 or PWFS_1700 of the paper).
- ``summed``: band intensities added before the slopes, as an ideal broadband CCD
  behind an achromatic prism would (the paper's "CCD with no dispersion").
- ``separate``: every band keeps its frames; their slopes are concatenated (the
  paper's "combined wavelength").

Calibration and measurement run through the same reduction, so the interaction matrix
always matches what the loop measures.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from soapy_pwfs.config.registry import BAND_REDUCTIONS
from soapy_pwfs.config.schema import SimulationConfig
from soapy_pwfs.errors import ConfigError


@BAND_REDUCTIONS.register("single")
@dataclass(frozen=True)
class SingleBand:
    """One band, ``control.band``."""

    band: int = 0
    keeps_bands_apart: ClassVar[bool] = False
    type_name: ClassVar[str]

    @classmethod
    def from_config(cls, config: SimulationConfig) -> SingleBand:
        n_bands = len(config.wfs.wavelengths_nm)
        band = config.control.band
        if band >= n_bands:
            raise ConfigError(
                "control.band", f"must be < {n_bands} (number of bands) for the single scheme"
            )
        return cls(band)

    def reduce(self, frames: np.ndarray) -> np.ndarray:
        return frames[..., self.band : self.band + 1, :, :]

    def sensed_bands(self, n_bands: int) -> tuple[int, ...]:
        return (self.band,)

    def cache_key(self) -> list:
        return ["single", self.band]


@BAND_REDUCTIONS.register("summed")
@dataclass(frozen=True)
class SummedBands:
    """All bands added before the slopes."""

    keeps_bands_apart: ClassVar[bool] = False
    type_name: ClassVar[str]

    @classmethod
    def from_config(cls, config: SimulationConfig) -> SummedBands:
        return cls()

    def reduce(self, frames: np.ndarray) -> np.ndarray:
        return frames.sum(axis=-3, keepdims=True)

    def sensed_bands(self, n_bands: int) -> tuple[int, ...]:
        return tuple(range(n_bands))

    def cache_key(self) -> list:
        return ["summed"]


@BAND_REDUCTIONS.register("separate")
@dataclass(frozen=True)
class SeparateBands:
    """Every band its own slopes, concatenated."""

    keeps_bands_apart: ClassVar[bool] = True
    type_name: ClassVar[str]

    @classmethod
    def from_config(cls, config: SimulationConfig) -> SeparateBands:
        return cls()

    def reduce(self, frames: np.ndarray) -> np.ndarray:
        return frames

    def sensed_bands(self, n_bands: int) -> tuple[int, ...]:
        return tuple(range(n_bands))

    def cache_key(self) -> list:
        # "all": the name earlier versions hashed, so cached matrices stay valid
        return ["all"]
