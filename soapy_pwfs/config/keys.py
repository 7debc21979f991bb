"""Where a component's parameter lives in the YAML: the one parameter-to-key table.

Components below the configuration layer (optics, detectors, photometry) take plain
parameters and raise :class:`~soapy_pwfs.errors.ParameterError` naming their own
parameter; the assembly turns it into a :class:`~soapy_pwfs.errors.ConfigError` on the
YAML key with :func:`config_key`, so every error the user sees names the key to fix.
The Soapy plug-in maps these keys on to Soapy's own with its translation table.
"""

from __future__ import annotations

#: Component parameter -> YAML key, where the two names differ or the section is not
#: the component's own.
PARAMETER_KEYS: dict[str, str] = {
    "detector_pupil_px": "wfs.detector_pupil_px",
    "oversampling": "wfs.oversampling",
    "pupil_separation_px": "wfs.pupil_separation_px",
    "detector_size_px": "wfs.pupil_separation_px",
    "focal_sampling": "wfs.focal_sampling",
    "pupil_edge": "wfs.pupil_edge",
    "modulation_arcsec": "wfs.modulation_arcsec",
    "n_modulation_points": "wfs.modulation_points",
    "wavelengths_nm": "wfs.wavelengths_nm",
    "wavelength_nm": "wfs.wavelengths_nm",
    "band_widths_nm": "wfs.bandwidths_nm",
    "glasses": "dispersion.glasses",
    "diameter_m": "telescope.diameter_m",
    "central_obstruction": "telescope.central_obstruction",
    "n_modes": "dm.n_modes",
    "magnitude": "photometry.magnitude",
    "svd_truncate_count": "control.svd_truncate_count",
    "rcond": "control.svd_rcond",
    "frame_time_s": "loop.frame_rate_hz",
    "shape": "wfs.detector_pupil_px",
}


def config_key(parameter: str, section: str | None = None) -> str:
    """YAML key of a component parameter.

    Parameters
    ----------
    parameter : str
        The name a component raised a :class:`~soapy_pwfs.errors.ParameterError` with.
    section : str, optional
        The section of the component that raised it (``"detector"``): a parameter not
        in the table is taken as a key of that section.
    """
    if parameter in PARAMETER_KEYS:
        return PARAMETER_KEYS[parameter]
    return f"{section}.{parameter}" if section else parameter
