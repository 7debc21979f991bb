"""The ``dispersion`` section: checks, and the per-band pupil offsets it implies."""

from __future__ import annotations

import numpy as np

from soapy_pwfs.config.schema import SimulationConfig
from soapy_pwfs.control.schemes import control_pair
from soapy_pwfs.errors import ConfigError, ParameterError
from soapy_pwfs.families import detector_member


def _prism(config: SimulationConfig):
    from soapy_pwfs.optics.dispersion import double_prism, single_prism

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


def band_pupil_offsets(config: SimulationConfig) -> np.ndarray | None:
    """Pupil offset of each band (px along x and y), or None when dispersion is off."""
    from soapy_pwfs.optics.dispersion import band_pupil_offsets_px

    disp = config.dispersion
    if not disp.enabled:
        return None
    try:
        return band_pupil_offsets_px(
            _prism(config),
            config.wfs.wavelengths_nm,
            reference_wavelength_nm(config),
            pupil_centre_px(config),
            disp.design_wavelength_nm,
        )
    except ParameterError as exc:
        key = "dispersion.glasses" if exc.parameter == "glasses" else "wfs.wavelengths_nm"
        raise ConfigError(key, exc.reason) from None


def band_groups(config: SimulationConfig) -> np.ndarray | None:
    """Measured band of each simulated band (contiguous equal groups), or None."""
    count = config.dispersion.measured_bands
    if count is None:
        return None
    n = len(config.wfs.wavelengths_nm)
    return np.arange(n) // (n // count)


def validate_dispersion(config: SimulationConfig) -> None:
    """Raise :class:`ConfigError` for an inconsistent ``dispersion`` section."""
    from soapy_pwfs.optics.dispersion import GLASSES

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
    band_pupil_offsets(config)  # glass ranges and the achromat solution, if enabled
    count = disp.measured_bands
    n = len(config.wfs.wavelengths_nm)
    if count is not None:
        if not detector_member(config).separates_bands:
            raise ConfigError(
                "dispersion.measured_bands",
                f"a {config.detector.type} detector sums every band into one image: remove "
                "it (or use detector.type: mkid)",
            )
        if count > n or n % count:
            divisors = [d for d in range(1, n + 1) if n % d == 0]
            raise ConfigError(
                "dispersion.measured_bands",
                f"must divide the number of bands ({n}) into equal groups: one of {divisors} "
                f"(got {count})",
            )
        if control_pair(config.control)[0] == "single" and config.control.band >= count:
            raise ConfigError(
                "control.band", f"must be < dispersion.measured_bands ({count}) for single"
            )
