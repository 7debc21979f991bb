"""The ``cmos`` detector type: a CMOS array (sCMOS / qCMOS) with per-pixel read noise."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from soapy_pwfs.config.registry import DETECTORS
from soapy_pwfs.config.schema import DetectorConfig, spec
from soapy_pwfs.detectors.read_noise import lognormal_read_noise_map
from soapy_pwfs.errors import ConfigError
from soapy_pwfs.families.integrating import IntegratingMember


@dataclass(frozen=True)
class CMOSDetectorConfig(DetectorConfig):
    """``detector`` keys of ``type: cmos``."""

    type: str = spec(
        "cmos",
        "Detector type: mkid (energy-resolving photon counter); ccd, emccd, eapd, cmos "
        "(integrating arrays: one summed band).",
        "",
        registry="detector",
    )
    read_noise_e: float = spec(
        0.0,
        "Median read noise over the pixels.",
        "e-",
        ge=0,
        soapy="eReadNoise",
        soapy_use="when_set",
    )
    read_noise_rms_e: float | None = spec(
        None,
        "Root-mean-square read noise over the pixels (>= the median: a log-normal map); "
        "null: every pixel at read_noise_e.",
        "e-",
        ge=0,
    )
    dark_current_e_s: float = spec(0.0, "Dark current per pixel.", "e-/s", ge=0)
    map_seed: int = spec(0, "Seed of the static read-noise map.", "", ge=0)


@DETECTORS.register("cmos")
class CMOSMember(IntegratingMember):
    """CMOS settings: a static log-normal read-noise map drawn from ``map_seed``."""

    Config = CMOSDetectorConfig

    def check(self) -> None:
        s = self.settings
        if s.read_noise_rms_e is not None and s.read_noise_rms_e < s.read_noise_e:
            raise ConfigError(
                "detector.read_noise_rms_e",
                f"must be >= detector.read_noise_e ({s.read_noise_e:g}): the rms over "
                "pixels of a log-normal map is at least its median",
            )
        if s.read_noise_rms_e is not None and s.read_noise_e == 0.0:
            raise ConfigError(
                "detector.read_noise_rms_e",
                "needs detector.read_noise_e > 0 (the map's median); remove it for none",
            )

    @property
    def background_electrons(self) -> float:
        return self.settings.dark_current_e_s * self.frame_time_s

    def read_noise_map(self, shape: tuple[int, int]) -> np.ndarray | float:
        """Each pixel's read noise [e- rms] (a scalar without a spread)."""
        s = self.settings
        if s.read_noise_rms_e is None or s.read_noise_rms_e == s.read_noise_e:
            return s.read_noise_e
        return lognormal_read_noise_map(
            shape, s.read_noise_e, s.read_noise_rms_e, np.random.default_rng(s.map_seed)
        )

    def array_arguments(self, shape: tuple[int, int]) -> dict[str, Any]:
        s = self.settings
        return {"read_noise_e": self.read_noise_map(shape), "dark_current_e_s": s.dark_current_e_s}
