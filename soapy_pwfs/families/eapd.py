"""The ``eapd`` detector type: a HgCdTe avalanche-photodiode array (SAPHIRA / C-RED One)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from soapy_pwfs.config.registry import DETECTORS
from soapy_pwfs.config.schema import DetectorConfig, spec
from soapy_pwfs.families.integrating import IntegratingMember


@dataclass(frozen=True)
class EAPDDetectorConfig(DetectorConfig):
    """``detector`` keys of ``type: eapd``."""

    type: str = spec(
        "eapd",
        "Detector type: mkid (energy-resolving photon counter); ccd, emccd, eapd, cmos "
        "(integrating arrays: one summed band).",
        "",
        registry="detector",
    )
    apd_gain: float = spec(50.0, "Avalanche gain at the operating bias.", "", ge=1)
    excess_noise_factor: float = spec(
        1.25, "Excess-noise factor F = <M^2>/<M>^2 of the avalanche (variance).", "", ge=1
    )
    read_noise_e: float = spec(
        0.0,
        "Read noise at unit gain (divided by apd_gain at the input).",
        "e-",
        ge=0,
        soapy="eReadNoise",
        soapy_use="when_set",
    )
    dark_current_e_s: float = spec(
        0.0,
        "Dark current (and glow) per pixel at the operating gain, input-referred.",
        "e-/s",
        ge=0,
    )
    background_e_s: float = spec(
        0.0,
        "Thermal background per pixel through the cold filter, input-referred.",
        "e-/s",
        ge=0,
    )


@DETECTORS.register("eapd")
class EAPDMember(IntegratingMember):
    """e-APD settings: gain divides the read noise, F multiplies the shot noise."""

    Config = EAPDDetectorConfig

    @property
    def background_electrons(self) -> float:
        s = self.settings
        return (s.dark_current_e_s + s.background_e_s) * self.frame_time_s

    def array_arguments(self, shape: tuple[int, int]) -> dict[str, Any]:
        s = self.settings
        return {
            "gain": s.apd_gain,
            "excess_noise_factor": s.excess_noise_factor if s.apd_gain > 1.0 else 1.0,
            "read_noise_e": s.read_noise_e,
            "dark_current_e_s": s.dark_current_e_s,
            "background_e_s": s.background_e_s,
        }
