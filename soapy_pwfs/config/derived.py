"""Quantities derived from a configuration by the optics' own helpers (one place, so
the validation, ``info``, the photon-stream checks and the build cannot disagree)."""

from __future__ import annotations

from soapy_pwfs.config.schema import SimulationConfig
from soapy_pwfs.optics.bands import BandModulation, band_modulations
from soapy_pwfs.optics.geometry import PyramidGeometry, make_geometry


def wfs_geometry(config: SimulationConfig) -> PyramidGeometry:
    """Detector, phase and FFT grids of ``config.wfs``.

    Raises
    ------
    ParameterError
        Inconsistent sampling, naming the optics parameter (see ``config_key``).
    """
    wfs = config.wfs
    return make_geometry(
        wfs.detector_pupil_px,
        wfs.oversampling,
        wfs.pupil_separation_px,
        focal_sampling=wfs.focal_sampling,
    )


def wfs_band_modulations(
    config: SimulationConfig,
    geometry: PyramidGeometry | None = None,
    require_fit: bool = False,
) -> tuple[BandModulation, ...]:
    """Modulation radius (lambda/D), points and field limit of every sensing band, as
    the optics build them (``wfs.modulation_points`` or the spacing rule)."""
    wfs = config.wfs
    return band_modulations(
        wfs.wavelengths_nm,
        config.telescope.diameter_m,
        wfs.modulation_arcsec,
        wfs_geometry(config) if geometry is None else geometry,
        wfs.modulation_points,
        wfs.modulation_spacing_lambda_over_d,
        require_fit=require_fit,
    )
