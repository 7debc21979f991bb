"""The paper's band-combination schemes: a band reduction paired with a reconstructor.

=============  ==================  ===============
scheme         band reduction      reconstructor
=============  ==================  ===============
``single``     ``single``          ``svd``
``summed``     ``summed``          ``svd``
``combined``   ``separate``        ``svd``
``weighted``   ``separate``        ``weighted``
``mmse``       ``separate``        ``mmse``
=============  ==================  ===============

The two families are orthogonal (:mod:`soapy_pwfs.control.band_reduction`,
:mod:`soapy_pwfs.control.reconstructors`): ``control.band_reduction`` and
``control.reconstructor`` pick any pair, ``control.scheme`` names one of the paper's.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from soapy_pwfs.config.registry import BAND_REDUCTIONS, RECONSTRUCTORS
from soapy_pwfs.errors import ConfigError, ParameterError
from soapy_pwfs.families.band_reductions import SeparateBands, SingleBand, SummedBands
from soapy_pwfs.families.protocols import BandReduction, Reconstructor
from soapy_pwfs.families.reconstructors import (
    MMSEReconstructor,
    SVDReconstructor,
    WeightedReconstructor,
)

#: Paper scheme name -> (band reduction, reconstructor).
PAPER_SCHEMES: dict[str, tuple[str, str]] = {
    "single": ("single", "svd"),
    "summed": ("summed", "svd"),
    "combined": ("separate", "svd"),
    "weighted": ("separate", "weighted"),
    "mmse": ("separate", "mmse"),
}
SCHEMES = tuple(PAPER_SCHEMES)
#: What a configuration that names neither part of a pair gets.
DEFAULT_BAND_REDUCTION, DEFAULT_RECONSTRUCTOR = PAPER_SCHEMES["combined"]


@dataclass(frozen=True)
class Scheme:
    """A band reduction and a reconstructor, as the sensor and the loop use them.

    Attributes
    ----------
    reduction : BandReduction
    reconstructor : Reconstructor
    """

    reduction: BandReduction
    reconstructor: Reconstructor

    @property
    def name(self) -> str:
        """The paper's name of the pair, else ``"<band reduction>+<reconstructor>"``."""
        return scheme_label(self.reduction.type_name, self.reconstructor.type_name)

    @property
    def band(self) -> int:
        """Band index of the single reduction (0 otherwise)."""
        return int(getattr(self.reduction, "band", 0))

    def reduce(self, frames: np.ndarray) -> np.ndarray:
        """(..., band, y, x) detected frames -> (..., band', y, x) frames to slope."""
        return self.reduction.reduce(frames)

    @property
    def noise_weighted(self) -> bool:
        """True when the reconstructor weights rows by the slope noise."""
        return self.reconstructor.noise_weighted


def scheme_label(band_reduction: str, reconstructor: str) -> str:
    """The paper's scheme name of a pair, or ``"<band reduction>+<reconstructor>"``."""
    for name, pair in PAPER_SCHEMES.items():
        if pair == (band_reduction, reconstructor):
            return name
    return f"{band_reduction}+{reconstructor}"


def make_scheme(name: str, band: int = 0, n_bands: int = 1) -> Scheme:
    """The paper's scheme ``name`` with default reconstructor settings (no truncation).

    Raises
    ------
    ParameterError
        For an unknown name, or a ``single`` band outside ``[0, n_bands)``.
    """
    if name not in PAPER_SCHEMES:
        raise ParameterError("scheme", f"must be one of {list(SCHEMES)} (got {name!r})")
    if name == "single" and not 0 <= band < n_bands:
        raise ParameterError("band", f"must be in [0, {n_bands - 1}] (got {band})")
    reduction_name, reconstructor_name = PAPER_SCHEMES[name]
    reduction = {
        "single": SingleBand(int(band)),
        "summed": SummedBands(),
        "separate": SeparateBands(),
    }[reduction_name]
    reconstructor = {
        "svd": SVDReconstructor(),
        "weighted": WeightedReconstructor(),
        "mmse": MMSEReconstructor(),
    }[reconstructor_name]
    return Scheme(reduction, reconstructor)


def control_pair(control) -> tuple[str, str]:
    """``(band reduction, reconstructor)`` names of a ``control`` section.

    Raises
    ------
    ConfigError
        When ``control.band_reduction`` or ``control.reconstructor`` disagrees with
        ``control.scheme``.
    """
    if control.scheme is None:
        return (
            control.band_reduction or DEFAULT_BAND_REDUCTION,
            control.reconstructor or DEFAULT_RECONSTRUCTOR,
        )
    pair = PAPER_SCHEMES[control.scheme]
    for key, given, implied in zip(
        ("band_reduction", "reconstructor"),
        (control.band_reduction, control.reconstructor),
        pair,
        strict=True,
    ):
        if given is not None and given != implied:
            raise ConfigError(
                f"control.{key}",
                f"{given!r} contradicts control.scheme: {control.scheme} (band reduction "
                f"{pair[0]}, reconstructor {pair[1]}); remove one of the two (with "
                "control.scheme: null, control.band_reduction and control.reconstructor "
                "pick any pair)",
            )
    return pair


def scheme_key(control) -> str:
    """The YAML key that chose the band reduction (for messages)."""
    return "control.scheme" if control.scheme is not None else "control.band_reduction"


def control_scheme(config) -> Scheme:
    """The checked band reduction and reconstructor of a configuration."""
    reduction_name, reconstructor_name = control_pair(config.control)
    reduction = BAND_REDUCTIONS.get(reduction_name).from_config(config)
    reconstructor = RECONSTRUCTORS.get(reconstructor_name).from_config(config)
    return Scheme(reduction, reconstructor)
