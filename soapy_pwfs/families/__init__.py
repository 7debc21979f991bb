"""Component families: detector, band reduction and reconstructor, each a registry.

See :mod:`soapy_pwfs.families.registry` for how a member is added and
:mod:`soapy_pwfs.families.protocols` for what a member must provide.
"""

from soapy_pwfs.families.protocols import BandReduction, Detector, DetectorMember, Reconstructor
from soapy_pwfs.families.registry import (
    BAND_REDUCTIONS,
    DETECTORS,
    RECONSTRUCTORS,
    REGISTRIES,
    Registry,
    load_builtin_members,
)

__all__ = [
    "BAND_REDUCTIONS",
    "DETECTORS",
    "RECONSTRUCTORS",
    "REGISTRIES",
    "BandReduction",
    "Detector",
    "DetectorMember",
    "Reconstructor",
    "Registry",
    "detector_member",
    "load_builtin_members",
]


def detector_member(config) -> DetectorMember:
    """The checked detector settings of ``config`` (the member its ``type`` names)."""
    return DETECTORS.get(config.detector.type).from_config(config)
