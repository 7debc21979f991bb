"""Checks of a configuration that need its values only, no physics model.

Run by the loader on every configuration: band order and overlap, layer fractions,
burn-in, photometric model keys. What needs the optics, the detector or the schemes
(sampling, modulation field, family combinations) is checked when the configuration is
resolved into a plan (:func:`soapy_pwfs.assembly.resolve`).
"""

from __future__ import annotations

import itertools
import math

from soapy_pwfs.config.schema import SimulationConfig
from soapy_pwfs.errors import ConfigError


def band_widths_nm(config: SimulationConfig) -> tuple[float, ...]:
    """Band widths (one per band since the loader), defaulting to 10 % of each centre."""
    widths = config.wfs.bandwidths_nm
    if widths is None:
        return tuple(0.1 * w for w in config.wfs.wavelengths_nm)
    return widths


def check_values(config: SimulationConfig) -> None:
    """Raise :class:`ConfigError` for keys that contradict each other.

    Raises
    ------
    ConfigError
        Naming the first offending key and the fix.
    """
    _check_bands(config)
    fractions = [layer.fraction for layer in config.atmosphere.layers]
    if abs(sum(fractions) - 1.0) > 1e-6:
        raise ConfigError(
            "atmosphere.layers",
            f"layer fractions must sum to 1 (got {sum(fractions):.6g} from {fractions})",
        )
    if config.loop.burn_in_frames >= config.loop.frames:
        raise ConfigError(
            "loop.burn_in_frames",
            f"must be smaller than loop.frames ({config.loop.frames}) "
            f"(got {config.loop.burn_in_frames})",
        )
    photometry = config.photometry
    if photometry.model == "blackbody" and photometry.temperature_k is None:
        raise ConfigError("photometry.temperature_k", "is required by the blackbody model")
    if photometry.model != "blackbody" and photometry.temperature_k is not None:
        raise ConfigError(
            "photometry.temperature_k", "is only used by the blackbody model: remove it"
        )
    if not math.isfinite(photometry.magnitude):
        raise ConfigError("photometry.magnitude", "must be finite")


def _check_bands(config: SimulationConfig) -> None:
    waves = config.wfs.wavelengths_nm
    if any(b <= a for a, b in itertools.pairwise(waves)):
        raise ConfigError(
            "wfs.wavelengths_nm",
            f"bands must be strictly increasing with no repeats (got {list(waves)})",
        )
    widths = band_widths_nm(config)
    for i in range(len(waves) - 1):
        upper = waves[i] + widths[i] / 2
        lower = waves[i + 1] - widths[i + 1] / 2
        if upper > lower:
            raise ConfigError(
                "wfs.bandwidths_nm",
                f"bands {waves[i]:g} and {waves[i + 1]:g} nm overlap ({upper:g} > {lower:g} nm);"
                " narrow them or move the centres apart",
            )
    for w, dw in zip(waves, widths, strict=True):
        if dw >= 2 * w:
            raise ConfigError("wfs.bandwidths_nm", f"width {dw:g} nm of band {w:g} nm reaches 0 nm")
