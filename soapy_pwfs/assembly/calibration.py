"""Matrices the loop derives from the calibration: per-band pseudo-inverses and the
on-line optical-gain compensation (issue 13).

The interaction matrix itself is measured by
:meth:`soapy_pwfs.families.sensor.PolychromaticSensor.interaction_matrix` and inverted by
:mod:`soapy_pwfs.control.reconstructor`; this module assembles what a run needs on
top of them before the first frame (the per-band pseudo-inverses once per simulation,
shared by its per-band telemetry and its optical-gain compensation).
"""

from __future__ import annotations

import numpy as np

from soapy_pwfs.assembly.build import Components
from soapy_pwfs.control.og_compensation import GainCompensation
from soapy_pwfs.control.og_estimator import (
    BandOpticalGainEstimator,
    DMStepGainEstimator,
    band_noise_variance_nm2,
)
from soapy_pwfs.control.reconstructor import svd_control_matrix


def band_control_matrices(components: Components) -> list[tuple[slice, np.ndarray]]:
    """(slope rows, float32 pseudo-inverse) of each band when the slopes keep bands apart.

    Each band's own pseudo-inverse on its own slopes gives a per-wavelength modal
    estimate (nm RMS per unit slope), from which per-band optical gains follow. Empty
    when the scheme reduces the bands to one slope vector.
    """
    slices = components.sensor.channel_slices
    if len(slices) < 2:
        return []
    return [
        (rows, svd_control_matrix(components.interaction[rows]).matrix.astype(np.float32))
        for rows in slices
    ]


def gain_compensation(
    components: Components, band_matrices: list[np.ndarray] | None = None
) -> GainCompensation | None:
    """On-line optical-gain estimation and compensation, or None (issue 13).

    ``band_matrices``: each band's pseudo-inverse (:func:`band_control_matrices`)
    when the caller has made them already; default: made here.
    """
    ctl = components.config.control
    if ctl.optical_gain_compensation == "none":
        return None
    sensor = components.sensor
    rows = sensor.channel_slices
    variance = sensor.slope_noise_variance()
    weights = 1.0 / np.sqrt(variance) if components.plan.scheme.noise_weighted else None
    compensation = GainCompensation(
        rows,
        components.interaction,
        None,
        ctl.optical_gain_compensation,
        weights,
        band_matrices=band_matrices,
    )
    if not components.config.detector.photon_noise:
        variance = np.zeros_like(variance)
    memory = {
        "time_constant_frames": ctl.optical_gain_time_constant_frames,
        "mode_pooling": ctl.optical_gain_mode_pooling,
    }
    waves = components.config.wfs.wavelengths_nm
    if ctl.optical_gain_signal == "dm_steps":
        loop_cm = components.control.matrix
        cov = np.stack(
            [
                (cm * loop_cm[:, r]) @ variance[r]
                for cm, r in zip(compensation.band_matrices, rows, strict=True)
            ]
        )
        compensation.estimator = DMStepGainEstimator(waves, ctl.gain * cov, **memory)
    else:
        noise = band_noise_variance_nm2(compensation.band_matrices, [variance[r] for r in rows])
        compensation.estimator = BandOpticalGainEstimator(waves, noise, **memory)
    return compensation
