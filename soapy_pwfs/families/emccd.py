"""The ``emccd`` detector type: an electron-multiplying CCD (OCAM2K class)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from soapy_pwfs.config.registry import DETECTORS
from soapy_pwfs.config.schema import DetectorConfig, spec
from soapy_pwfs.detectors.em_register import em_excess_noise_factor
from soapy_pwfs.errors import ConfigError
from soapy_pwfs.families.integrating import IntegratingMember


@dataclass(frozen=True)
class EMCCDDetectorConfig(DetectorConfig):
    """``detector`` keys of ``type: emccd``."""

    type: str = spec(
        "emccd",
        "Detector type: mkid (energy-resolving photon counter); ccd, emccd, eapd, cmos "
        "(integrating arrays: one summed band).",
        "",
        registry="detector",
    )
    em_gain: float = spec(1000.0, "Mean gain of the electron-multiplying register.", "", ge=1)
    em_stages: int = spec(
        604, "Multiplication elements of the register (sets the excess noise).", "", ge=1
    )
    read_noise_e: float = spec(
        0.0,
        "Read noise of the output amplifier (divided by em_gain at the input).",
        "e-",
        ge=0,
        soapy="eReadNoise",
        soapy_use="when_set",
    )
    cic_e: float = spec(
        0.0, "Clock-induced charge per pixel per frame (multiplied as signal).", "e-", ge=0
    )
    dark_current_e_s: float = spec(0.0, "Dark current per pixel.", "e-/s", ge=0)
    photon_counting: bool = spec(
        False, "Threshold each pixel (no excess noise, coincident photons lost)."
    )
    pc_threshold_sigma: float = spec(
        5.0, "Photon-counting threshold in output read-noise rms.", "", gt=0
    )


@DETECTORS.register("emccd")
class EMCCDMember(IntegratingMember):
    """EMCCD settings: the register's gain and stages give its excess-noise factor."""

    Config = EMCCDDetectorConfig

    def check(self) -> None:
        s = self.settings
        if s.em_gain ** (1.0 / s.em_stages) > 2.0:
            raise ConfigError(
                "detector.em_gain",
                f"{s.em_gain:g} needs more than a doubling per stage over {s.em_stages} "
                "stages: raise detector.em_stages or lower the gain",
            )
        if s.photon_counting and s.read_noise_e == 0.0:
            raise ConfigError(
                "detector.photon_counting",
                "needs detector.read_noise_e > 0 (the threshold is pc_threshold_sigma read-"
                "noise rms; with no read noise every electron would count, set it)",
            )

    @property
    def excess_noise_factor(self) -> float:
        """F^2 of the register (-> 2 at high gain)."""
        return em_excess_noise_factor(self.settings.em_gain, self.settings.em_stages)

    @property
    def background_electrons(self) -> float:
        s = self.settings
        return s.cic_e + s.dark_current_e_s * self.frame_time_s

    @property
    def linear(self) -> bool:
        return not self.settings.photon_counting

    def array_arguments(self, shape: tuple[int, int]) -> dict[str, Any]:
        s = self.settings
        return {
            "gain": s.em_gain,
            "excess_noise_factor": self.excess_noise_factor,
            "read_noise_e": s.read_noise_e,
            "dark_current_e_s": s.dark_current_e_s,
            "spurious_charge_e": s.cic_e,
            "photon_counting": s.photon_counting,
            "threshold_sigma": s.pc_threshold_sigma,
        }
