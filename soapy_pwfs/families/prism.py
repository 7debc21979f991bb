"""The ``dispersion`` section: the pyramid prism and the per-band pupil offsets it gives."""

from __future__ import annotations

import numpy as np

from soapy_pwfs.config.keys import config_key
from soapy_pwfs.config.schema import SimulationConfig
from soapy_pwfs.errors import ConfigError, ParameterError
from soapy_pwfs.optics.dispersion import (
    GLASSES,
    Prism,
    band_pupil_offsets_px,
    double_prism,
    single_prism,
)


def _prism(config: SimulationConfig) -> Prism:
    disp = config.dispersion
    # The layout's deviation only scales the angles; offsets in px do not depend on it.
    deviation = 0.01
    if len(disp.glasses) == 1:
        return single_prism(disp.glasses[0], deviation, disp.design_wavelength_nm)
    return double_prism(*disp.glasses, deviation, disp.design_wavelength_nm)


def reference_wavelength_nm(config: SimulationConfig) -> float:
    """Wavelength whose pupils sit on the pixel grid: the key, or the middle of the bands."""
    ref = config.dispersion.reference_wavelength_nm
    if ref is not None:
        return float(ref)
    waves = config.wfs.wavelengths_nm
    return 0.5 * (waves[0] + waves[-1])


def pupil_centre_px(config: SimulationConfig) -> float:
    """Design axis-to-pupil-centre distance along x, px (default: this sensor's layout)."""
    disp, wfs = config.dispersion, config.wfs
    if disp.pupil_centre_px is not None:
        return float(disp.pupil_centre_px)
    return 0.5 * (wfs.detector_pupil_px + wfs.pupil_separation_px)


def check_glasses(config: SimulationConfig) -> None:
    """Raise :class:`ConfigError` for a prism the glass table cannot make."""
    disp = config.dispersion
    if len(disp.glasses) not in (1, 2):
        raise ConfigError(
            "dispersion.glasses",
            f"give one glass (single pyramid) or two (double pyramid), got {list(disp.glasses)}",
        )
    for name in disp.glasses:
        if name not in GLASSES:
            raise ConfigError(
                "dispersion.glasses", f"unknown glass {name!r}; choose from {sorted(GLASSES)}"
            )


def band_pupil_offsets(
    config: SimulationConfig, wavelengths_nm: np.ndarray | None = None
) -> np.ndarray | None:
    """Pupil offset of each band (px along x and y), or None when dispersion is off.

    ``wavelengths_nm``: the offsets at these wavelengths instead (each wavelength sample
    of a broadband band has its own).

    Raises
    ------
    ConfigError
        On ``dispersion.glasses`` or ``wfs.wavelengths_nm`` (a band outside a glass's
        tabulated range, a double prism without an achromat solution).
    """
    check_glasses(config)
    disp = config.dispersion
    if not disp.enabled:
        return None
    try:
        return band_pupil_offsets_px(
            _prism(config),
            config.wfs.wavelengths_nm if wavelengths_nm is None else wavelengths_nm,
            reference_wavelength_nm(config),
            pupil_centre_px(config),
            disp.design_wavelength_nm,
        )
    except ParameterError as exc:
        key = config_key(exc.parameter) if exc.parameter == "glasses" else "wfs.wavelengths_nm"
        raise ConfigError(key, exc.reason) from None
