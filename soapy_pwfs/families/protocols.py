"""The seams between the simulation and its interchangeable components.

``build.py`` and the loop rely on these and nothing more, so a new member of a family
only has to satisfy its protocol (checked with ``isinstance`` in the tests).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Any, ClassVar, Protocol, runtime_checkable

import numpy as np

if TYPE_CHECKING:
    from soapy_pwfs.config.schema import SimulationConfig
    from soapy_pwfs.control.reconstructor import ControlMatrix


@runtime_checkable
class Detector(Protocol):
    """A WFS detector: mean photons per pixel per band in, counts per pixel out."""

    shape: tuple[int, int]
    n_output_bands: int
    alive_mask: np.ndarray

    def expected_counts(self, photons: np.ndarray) -> np.ndarray:
        """``(band, y, x)`` mean photons per frame -> ``(band', y, x)`` mean counts."""
        ...

    def detect(self, photons: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """One noisy frame of counts, ``(band', y, x)``."""
        ...


@runtime_checkable
class DetectorMember(Protocol):
    """The configuration side of a detector type (``detector.type``)."""

    type_name: ClassVar[str]
    #: Its settings: a frozen dataclass subclassing ``config.schema.DetectorConfig``.
    Config: ClassVar[type]
    #: True when the frames keep the bands apart (an energy-resolving detector).
    separates_bands: ClassVar[bool]

    @classmethod
    def from_config(cls, config: SimulationConfig) -> DetectorMember:
        """Checked settings (ConfigError naming the exact key) for this configuration."""
        ...

    def build(self, shape: tuple[int, int]) -> Detector:
        """The detector for a ``(ny, nx)`` frame."""
        ...

    def cache_key(self) -> dict[str, Any]:
        """What calibrations depend on (hashed into the interaction-matrix key)."""
        ...

    @property
    def linear(self) -> bool:
        """True when counts are proportional to flux (then calibration ignores flux)."""
        ...

    @property
    def has_background(self) -> bool:
        """True when the detector counts without light (dark counts, hot pixels)."""
        ...

    def resolving_power_per_band(self, wavelengths_nm: tuple[float, ...]) -> list | None:
        """Energy resolution R per band, or None for a detector without one."""
        ...


@runtime_checkable
class BandReduction(Protocol):
    """How detected bands become the frames the slopes are computed from."""

    type_name: ClassVar[str]
    #: True when each band keeps its own slopes (the interaction matrix stacks them).
    keeps_bands_apart: ClassVar[bool]

    def reduce(self, frames: np.ndarray) -> np.ndarray:
        """``(..., band, y, x)`` detected frames -> ``(..., band', y, x)``."""
        ...

    def sensed_bands(self, n_bands: int) -> tuple[int, ...]:
        """Indices of the bands whose light reaches the slopes."""
        ...

    def cache_key(self) -> list:
        """This reduction's part of the interaction-matrix cache key."""
        ...


@runtime_checkable
class Reconstructor(Protocol):
    """Interaction matrix -> control matrix."""

    type_name: ClassVar[str]
    #: True when the rows are weighted by the slope noise (the loop's gain estimator
    #: and compensation follow the same weighting).
    noise_weighted: ClassVar[bool]
    #: True when it is the plain or weighted least-squares inverse that on-line
    #: optical-gain compensation modifies.
    least_squares: ClassVar[bool]

    def control_matrix(
        self,
        interaction: np.ndarray,
        noise_variance: Callable[[], np.ndarray],
        mode_variance_nm2: Callable[[], np.ndarray],
    ) -> ControlMatrix:
        """The control matrix; it calls the providers only for what it needs.

        Parameters
        ----------
        interaction : numpy.ndarray
            ``(n_slopes, n_modes)`` slopes per nm RMS of each mode.
        noise_variance : callable
            ``() -> (n_slopes,)`` slope noise variance.
        mode_variance_nm2 : callable
            ``() -> (n_modes,)`` open-loop variance of each mode [nm^2] (costly).
        """
        ...
