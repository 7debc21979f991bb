"""What a configuration's detector does with the light: its QE per band and its format.

``detector.quantum_efficiency_curve`` makes each band's QE the curve weighted by the
source spectrum inside the band (:func:`~soapy_pwfs.detectors.qe_curve.band_quantum_efficiency`),
times ``detector.quantum_efficiency`` (a factor: fill factor, a window). The array's
format and fastest frame rate (``detector.format_px``, ``detector.max_frame_rate_hz``)
bound the sensor's frame: a frame the detector cannot read is a configuration error.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from soapy_pwfs.config.checks import band_widths_nm
from soapy_pwfs.config.presets import qe_curve_path, read_preset
from soapy_pwfs.config.schema import SimulationConfig
from soapy_pwfs.detectors.qe_curve import QECurve, band_quantum_efficiency
from soapy_pwfs.errors import ConfigError, ParameterError
from soapy_pwfs.physics.source_spectrum import SpectralShape, read_two_column_csv

__all__ = [
    "check_detector_format",
    "effective_quantum_efficiency",
    "preset_override_warnings",
    "with_band_qe",
]


def effective_quantum_efficiency(
    config: SimulationConfig, shape: SpectralShape | None
) -> tuple[float, ...] | None:
    """Each band's QE from ``detector.quantum_efficiency_curve`` (None without a curve).

    Parameters
    ----------
    config : SimulationConfig
    shape : callable or None
        The source's photon spectral density per nm (None: flat inside each band).

    Raises
    ------
    ConfigError
        On ``detector.quantum_efficiency_curve``: unknown name, unreadable file, or a
        curve that leaves a sensed band with no QE at all.
    """
    det = config.detector
    if det.quantum_efficiency_curve is None:
        return None
    path = qe_curve_path(det.quantum_efficiency_curve)
    try:
        table = read_two_column_csv(path, "quantum_efficiency_curve", "quantum_efficiency")
        curve = QECurve(table[:, 0], table[:, 1], source=str(path))
    except ParameterError as exc:
        raise ConfigError(f"detector.{exc.parameter}", exc.reason) from None
    waves = config.wfs.wavelengths_nm
    per_band = band_quantum_efficiency(curve, waves, band_widths_nm(config), shape)
    factor = np.asarray(det.quantum_efficiency, dtype=float)
    qe = per_band * (factor if factor.size == per_band.size else factor[0])
    if not np.all(qe > 0.0):
        blind = [w for w, q in zip(waves, qe, strict=True) if not q > 0.0]
        raise ConfigError(
            "detector.quantum_efficiency_curve",
            f"{det.quantum_efficiency_curve!r} has no QE at {blind} nm: this detector cannot "
            "see those bands (remove them from wfs.wavelengths_nm or use another detector)",
        )
    return tuple(float(q) for q in qe)


def with_band_qe(config: SimulationConfig, qe: tuple[float, ...]) -> SimulationConfig:
    """``config`` whose detector holds the per-band QE ``qe`` (what its member builds)."""
    return dataclasses.replace(
        config, detector=dataclasses.replace(config.detector, quantum_efficiency=qe)
    )


def check_detector_format(config: SimulationConfig, frame_shape: tuple[int, int]) -> None:
    """ConfigError when the sensor's frame does not fit the array or its frame rate.

    Raises
    ------
    ConfigError
        On ``detector.format_px`` (the frame is larger than the array) or
        ``loop.frame_rate_hz`` (faster than ``detector.max_frame_rate_hz``).
    """
    det = config.detector
    if det.format_px is not None:
        if len(det.format_px) != 2:
            raise ConfigError("detector.format_px", f"must be [ny, nx] (got {list(det.format_px)})")
        ny, nx = det.format_px
        if frame_shape[0] > ny or frame_shape[1] > nx:
            raise ConfigError(
                "detector.format_px",
                f"the sensor's frame is {frame_shape[0]} x {frame_shape[1]} px but the array "
                f"has {ny} x {nx}: use fewer pupil pixels (wfs) or a larger array",
            )
    rate = config.loop.frame_rate_hz
    if math.isfinite(det.max_frame_rate_hz) and rate > det.max_frame_rate_hz:
        raise ConfigError(
            "loop.frame_rate_hz",
            f"{rate:g} Hz is faster than the detector reads ({det.max_frame_rate_hz:g} Hz, "
            "detector.max_frame_rate_hz)",
        )


def preset_override_warnings(config: SimulationConfig) -> list[str]:
    """A warning naming each ``detector`` key whose configured value replaces the
    preset's (the configuration wins; a shipped configuration that spells out an ideal
    detector keeps it under ``--set detector.preset=...`` unless the key is removed)."""
    name = config.detector.preset
    if name is None:
        return []
    preset = read_preset(name)["detector"]
    changed = []
    for key, value in preset.items():
        mine = getattr(config.detector, key, None)
        theirs = tuple(value) if isinstance(value, list) else value
        if isinstance(mine, tuple) and not isinstance(theirs, tuple):
            theirs = (theirs,) * len(mine)
        if isinstance(theirs, tuple) and len(theirs) == 1 and isinstance(mine, tuple):
            theirs = theirs * len(mine)
        if mine != theirs and not _same_number(mine, theirs):
            changed.append(f"{key} = {mine!r} (preset: {value!r})")
    if not changed:
        return []
    return [
        f"detector: the configuration overrides preset {name!r}: "
        + "; ".join(changed)
        + ". Remove those keys to use the published detector"
    ]


def _same_number(a: object, b: object) -> bool:
    try:
        return bool(np.allclose(np.asarray(a, dtype=float), np.asarray(b, dtype=float), rtol=0))
    except (TypeError, ValueError):
        return False
