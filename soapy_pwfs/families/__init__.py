"""Component families: wavefront sensor, detector, band reduction and reconstructor.

Each family is a registry (:mod:`soapy_pwfs.config.registry`) from the name a YAML file
gives to a member class here; :mod:`soapy_pwfs.families.protocols` says what a member
and its component must provide.
"""

from soapy_pwfs.config.registry import (
    BAND_REDUCTIONS,
    DETECTORS,
    RECONSTRUCTORS,
    REGISTRIES,
    WAVEFRONT_SENSORS,
    Registry,
    load_builtin_members,
)
from soapy_pwfs.families.protocols import (
    BandReduction,
    CorrelatedCounts,
    DeadTimeDetector,
    Detector,
    DetectorMember,
    EnergyResolvingMember,
    ModulatedSensorMember,
    PhotonCounter,
    PhotonCountingMember,
    PhotonEvents,
    PixelCovarianceSignals,
    PointResolvedOptics,
    Reconstructor,
    SensorOptics,
    SignalModel,
    SoapySampledMember,
    SubstepOptics,
    WavefrontSensorMember,
    modulation_points,
)

__all__ = [
    "BAND_REDUCTIONS",
    "DETECTORS",
    "RECONSTRUCTORS",
    "REGISTRIES",
    "WAVEFRONT_SENSORS",
    "BandReduction",
    "CorrelatedCounts",
    "DeadTimeDetector",
    "Detector",
    "DetectorMember",
    "EnergyResolvingMember",
    "ModulatedSensorMember",
    "PhotonCounter",
    "PhotonCountingMember",
    "PhotonEvents",
    "PixelCovarianceSignals",
    "PointResolvedOptics",
    "Reconstructor",
    "Registry",
    "SensorOptics",
    "SignalModel",
    "SoapySampledMember",
    "SubstepOptics",
    "WavefrontSensorMember",
    "detector_member",
    "load_builtin_members",
    "modulation_points",
    "wfs_member",
]


def detector_member(config) -> DetectorMember:
    """The checked detector settings of ``config`` (the member its ``type`` names)."""
    return DETECTORS.get(config.detector.type).from_config(config)


def wfs_member(config) -> WavefrontSensorMember:
    """The checked wavefront-sensor settings of ``config`` (the member its ``type`` names)."""
    return WAVEFRONT_SENSORS.get(config.wfs.type).from_config(config)
