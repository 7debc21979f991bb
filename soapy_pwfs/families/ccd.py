"""The ``ccd`` detector type: an integrating array that sums the bands."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

from soapy_pwfs.config.registry import DETECTORS
from soapy_pwfs.config.schema import DetectorConfig, SimulationConfig, spec
from soapy_pwfs.detectors.ccd import CCDDetector
from soapy_pwfs.errors import ConfigError
from soapy_pwfs.families.checks import frame_time_s, require_finite, settings_cache_key


@dataclass(frozen=True)
class CCDDetectorConfig(DetectorConfig):
    """``detector`` keys of ``type: ccd``."""

    type: str = spec(
        "ccd",
        "Detector type: mkid (energy-resolving photon counter); ccd, emccd, eapd, cmos "
        "(integrating arrays: one summed band).",
        "",
        registry="detector",
    )
    read_noise_e: float = spec(
        0.0,
        "CCD read noise per pixel (MKIDs have none).",
        "e-",
        ge=0,
        soapy="eReadNoise",
        soapy_use="when_set",
    )


@DETECTORS.register("ccd")
class CCDMember:
    """CCD settings of a configuration, and the :class:`CCDDetector` they make."""

    Config: ClassVar[type] = CCDDetectorConfig
    separates_bands: ClassVar[bool] = False
    type_name: ClassVar[str]

    def __init__(self, settings: CCDDetectorConfig, frame_time_s: float) -> None:
        self.settings = settings
        self.frame_time_s = frame_time_s

    @classmethod
    def from_config(cls, config: SimulationConfig) -> CCDMember:
        """Settings checked beyond the schema's bounds."""
        det = config.detector
        if not isinstance(det, CCDDetectorConfig):
            raise ConfigError("detector.type", f"is {det.type!r}, not 'ccd'")
        require_finite("detector.read_noise_e", det.read_noise_e, "use 0 for a noiseless readout")
        return cls(det, frame_time_s(config))

    def build(self, shape: tuple[int, int], channels=None) -> CCDDetector:
        """The detector (``channels``: the wavelength samples it receives, each summed
        into one image with its band's QE; a broadband CCD)."""
        qe = self.settings.quantum_efficiency
        # One QE for every band multiplies the summed image; per-band values weigh
        # each band before the sum (two ways to round, so keep the scalar path).
        return CCDDetector(
            shape,
            self.frame_time_s,
            read_noise_e=self.settings.read_noise_e,
            quantum_efficiency=qe[0] if len(set(qe)) == 1 else list(qe),
            channel_band=None if channels is None else channels.band,
        )

    def cache_key(self) -> dict[str, Any]:
        """Every setting but photon noise (calibration is noiseless)."""
        return settings_cache_key(self.settings) | {"photon_noise": None}

    @property
    def linear(self) -> bool:
        """Charge is proportional to flux (read noise is zero-mean)."""
        return True

    @property
    def has_background(self) -> bool:
        """No dark current is modelled: a CCD frame without light is read noise only."""
        return False

    def realism(self) -> dict[str, Any]:
        """Read noise (no gain, no background modelled)."""
        return {"read_noise_e": self.settings.read_noise_e}

    def resolving_power_per_band(self, wavelengths_nm: tuple[float, ...]) -> None:
        """A CCD has no energy resolution."""
        return None
