"""A configuration resolved once into everything the rest of the package reads.

``resolve(config) -> Plan`` checks the combinations the schema cannot (sampling,
modulation field, families together, frame builder, MKID bins) and computes, once, what
they imply: the wavefront-sensor member with its sampling, the detector member, the
scheme (band reduction + reconstructor), the photons per band, the measured-band groups
and the warnings. Validation is resolving: a configuration is valid when it has a plan.
``soapy_pwfs info``, the preflight checks, the build, the photon stream and the Soapy
plug-in all read the plan instead of deriving these again.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from soapy_pwfs.assembly.checks import (
    band_groups,
    check_families,
    check_modal_gains,
    check_modes,
    check_stream_members,
    flux_warnings,
    modal_gain_warnings,
    sampling_warnings,
)
from soapy_pwfs.assembly.detector_response import (
    check_detector_format,
    effective_quantum_efficiency,
    preset_override_warnings,
    with_band_qe,
)
from soapy_pwfs.assembly.flux import detected_photons_per_band, photons_per_band
from soapy_pwfs.assembly.spectrum import (
    source_shape,
    source_spectrum_table,
    spectral_channels,
    weighted_sampling,
)
from soapy_pwfs.config import loader
from soapy_pwfs.config.checks import band_widths_nm
from soapy_pwfs.config.schema import SimulationConfig
from soapy_pwfs.detectors.energy import SpectralChannels
from soapy_pwfs.families import detector_member, wfs_member
from soapy_pwfs.families.protocols import DetectorMember, WavefrontSensorMember, modulation_points
from soapy_pwfs.families.schemes import Scheme, control_scheme
from soapy_pwfs.optics.spectral import SpectralSampling
from soapy_pwfs.stream.builders import frame_builder_warnings, uses_stream, validate_frame_builder


@dataclass(frozen=True)
class Plan:
    """A checked configuration and what it implies, computed once.

    Attributes
    ----------
    config : SimulationConfig
    wfs : WavefrontSensorMember
        The ``wfs.type`` member, with its derived sampling (for the pyramid: geometry,
        band modulations, prism offsets).
    detector : DetectorMember
        The ``detector.type`` member.
    scheme : Scheme
        Band reduction and reconstructor.
    photons_per_band : numpy.ndarray
        Mean photons per frame entering the WFS in each band.
    detected_per_band : numpy.ndarray
        The same times the quantum efficiency (mean detected photons per frame).
    band_groups : numpy.ndarray or None
        Measured bin of each simulated band, or None (one bin per band).
    sampling : SpectralSampling or None
        The wavelength samples inside the bands (``wfs.spectral_samples``) with the
        source spectrum's photon shares, or None (each band at its centre).
    channels : SpectralChannels or None
        Each sample's true spectrum, for an energy-resolving detector; None without
        samples.
    warnings : tuple of str
        Advice that does not stop a run (results of record come only from plans
        without warnings).
    """

    config: SimulationConfig
    wfs: WavefrontSensorMember
    detector: DetectorMember
    scheme: Scheme
    photons_per_band: np.ndarray
    detected_per_band: np.ndarray
    band_groups: np.ndarray | None
    sampling: SpectralSampling | None
    channels: SpectralChannels | None
    warnings: tuple[str, ...]

    @property
    def quantum_efficiency(self) -> tuple[float, ...]:
        """Each band's QE as the detector applies it (the curve's, where there is one)."""
        qe = self.detector.settings.quantum_efficiency
        return tuple(qe) if len(qe) == self.n_bands else tuple(qe) * self.n_bands

    @property
    def n_bands(self) -> int:
        """Simulated bands (``wfs.wavelengths_nm``)."""
        return len(self.config.wfs.wavelengths_nm)

    @property
    def band_widths_nm(self) -> tuple[float, ...]:
        """Width of each band, nm (the key, or 10 % of each centre)."""
        return band_widths_nm(self.config)

    @property
    def frame_time_s(self) -> float:
        """One WFS frame (one modulation cycle), s."""
        return 1.0 / self.config.loop.frame_rate_hz

    @property
    def uses_stream(self) -> bool:
        """True when the loop's frames come from the MKID photon stream."""
        return uses_stream(self.config)

    @property
    def turbulence_step_s(self) -> float:
        """Time between reads of the turbulence, s: a frame, or a sub-step of the
        modulation cycle when the photon stream reads it every sub-step."""
        fb = self.config.frame_builder
        if self.uses_stream and fb.turbulence_update == "substep":
            return self.frame_time_s / fb.n_substeps
        return self.frame_time_s


def resolve(config: SimulationConfig) -> Plan:
    """Check a configuration across its sections and compute what it implies.

    Raises
    ------
    ConfigError
        Naming the first offending key and the fix, before anything expensive is built.
    """
    wfs = wfs_member(config)
    detector = detector_member(config)
    scheme = control_scheme(config)
    check_families(config, detector, scheme)
    check_modes(config, wfs.n_phase)
    check_modal_gains(config)
    check_stream_members(config, wfs, detector)
    validate_frame_builder(config, modulation_points(wfs))
    groups = band_groups(config, detector)
    table = source_spectrum_table(config)
    photons = photons_per_band(config, table)
    photons.setflags(write=False)
    shape = source_shape(config, table)
    sampling = weighted_sampling(wfs.sampling, shape)
    check_detector_format(config, wfs.frame_shape)
    band_qe = effective_quantum_efficiency(config, shape)
    if band_qe is not None:  # the member builds the detector with the curve's band QE
        detector = detector_member(with_band_qe(config, band_qe))
    detected = detected_photons_per_band(config, photons, band_qe)
    detected.setflags(write=False)
    warnings = (
        sampling_warnings(config, wfs, scheme)
        + frame_builder_warnings(config, float(np.sum(detected)))
        + flux_warnings(config, detected, detector)
        + modal_gain_warnings(config)
        + preset_override_warnings(config)
    )
    channels = spectral_channels(sampling, shape)
    return Plan(
        config,
        wfs,
        detector,
        scheme,
        photons,
        detected,
        groups,
        sampling,
        channels,
        tuple(warnings),
    )


def plan_from_dict(data: Mapping[str, Any] | None) -> Plan:
    """:func:`resolve` of :func:`~soapy_pwfs.config.loader.config_from_dict`."""
    return resolve(loader.config_from_dict(data))


def config_from_dict(data: Mapping[str, Any] | None) -> SimulationConfig:
    """The configuration of a nested mapping, checked completely (schema and
    combinations): :func:`plan_from_dict` without the plan."""
    return plan_from_dict(data).config


def load_plan(path: str | Path, overrides: Mapping[str, Any] | None = None) -> Plan:
    """Read a YAML configuration (dotted ``overrides`` applied) and resolve it."""
    return resolve(loader.load_config(path, overrides))


def load_config(path: str | Path, overrides: Mapping[str, Any] | None = None) -> SimulationConfig:
    """Read a YAML configuration and check it completely (schema and combinations).

    Parameters
    ----------
    path : str or pathlib.Path
        YAML file.
    overrides : mapping, optional
        Dotted keys (``"loop.frames"``) replacing values of the file.

    Raises
    ------
    ConfigError
        Naming the first offending key and the fix.
    """
    return load_plan(path, overrides).config
