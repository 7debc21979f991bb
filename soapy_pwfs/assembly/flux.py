"""Photons per band of a configuration: the guide star through the photometric model."""

from __future__ import annotations

import numpy as np

from soapy_pwfs.config.checks import band_widths_nm
from soapy_pwfs.config.schema import SimulationConfig
from soapy_pwfs.errors import ConfigError, ParameterError
from soapy_pwfs.physics.photometry import photons_per_frame
from soapy_pwfs.physics.source_spectrum import SpectrumTable


def photons_per_band(config: SimulationConfig, spectrum: SpectrumTable | None = None) -> np.ndarray:
    """Mean photons per frame per band entering the WFS of a configuration.

    ``photometry.photons_per_frame`` when given (one per band since the loader), else
    :func:`~soapy_pwfs.physics.photometry.photons_per_frame` of the guide star (``spectrum``:
    the ``photometry.spectrum_csv`` table of ``model: table``, read by the caller).

    Raises
    ------
    ConfigError
        Naming the ``photometry`` key a photometric model refuses.
    """
    phot = config.photometry
    if phot.photons_per_frame is not None:
        return np.array(phot.photons_per_frame, dtype=float)
    try:
        return photons_per_frame(
            phot.magnitude,
            config.wfs.wavelengths_nm,
            band_widths_nm(config),
            model=phot.model,
            diameter_m=config.telescope.diameter_m,
            central_obstruction=config.telescope.central_obstruction,
            frame_time_s=1.0 / config.loop.frame_rate_hz,
            throughput=phot.throughput,
            temperature_k=phot.temperature_k,
            reference_band=phot.reference_band,
            spectrum=spectrum,
        )
    except ParameterError as exc:
        raise ConfigError(f"photometry.{exc.parameter}", exc.reason) from None


def detected_photons_per_band(
    config: SimulationConfig, photons: np.ndarray, band_qe: tuple[float, ...] | None = None
) -> np.ndarray:
    """Mean detected photons per frame in each band (flux times quantum efficiency;
    ``band_qe``: each band's QE from the detector's curve, else the configured QE)."""
    qe = np.asarray(config.detector.quantum_efficiency if band_qe is None else band_qe, float)
    return photons * (qe if len(qe) == len(photons) else qe[0])
