"""``wfs.type: oot_phase_contrast``: a Zernike-like phase-contrast sensor.

Each pupil pixel is re-imaged with intensity ``(1 + sin(phi - <phi>)) / 2`` of its
light: the signal is linear in the piston-free phase for small phases and the frame is
the pupil itself. It has no modulation cycle (the photon stream refuses it).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any, ClassVar

import numpy as np

from soapy_pwfs.config.registry import WAVEFRONT_SENSORS
from soapy_pwfs.config.schema import SimulationConfig, WFSConfig, spec
from soapy_pwfs.errors import ConfigError
from soapy_pwfs.optics.geometry import circular_pupil


@dataclass(frozen=True)
class PhaseContrastConfig(WFSConfig):
    """``wfs`` keys of ``type: oot_phase_contrast``."""

    type: str = spec("oot_phase_contrast", "Wavefront sensor type.", "", registry="wfs")
    pixels_across: int = spec(
        24,
        "Phase (and detector) pixels across the pupil.",
        "px",
        ge=8,
        soapy="pupilSize",
        soapy_use="derived",
    )


class PhaseContrastOptics:
    """Noiseless images: pupil pixel p re-imaged with (1 + sin(phase - mean)) / 2."""

    def __init__(self, pupil: np.ndarray, wavelengths_nm: tuple[float, ...]) -> None:
        self.pupil = pupil
        self._inside = pupil > 0
        self._rad_per_nm = 2 * np.pi / np.asarray(wavelengths_nm)[:, None, None]
        self._norm = 2.0 * pupil.sum()

    def intensities(self, opd_nm: np.ndarray) -> np.ndarray:
        opd = np.asarray(opd_nm, dtype=float)
        piston = opd[:, self._inside].mean(axis=-1)[:, None, None]
        phase = (opd - piston)[:, None] * self._rad_per_nm  # (N, band, y, x)
        return self.pupil**2 * (1.0 + np.sin(phase)) / self._norm

    def intensity(self, opd_nm: np.ndarray) -> np.ndarray:
        return self.intensities(np.asarray(opd_nm)[None])[0]


class PhaseContrastSignals:
    """S = (I - I_ref) / <I_ref> on the illuminated, working pixels."""

    def __init__(self, valid: np.ndarray) -> None:
        self.valid = valid
        self.n_slopes = int(valid.sum())
        self.reference = np.zeros(self.n_slopes)

    def _normalised(self, frames: np.ndarray) -> np.ndarray:
        values = np.asarray(frames, dtype=float)[..., self.valid]
        norm = values.mean(axis=-1, keepdims=True)
        return np.where(norm > 0, values / np.where(norm > 0, norm, 1.0), 0.0)

    def set_reference(self, frames: np.ndarray) -> None:
        self.reference = self._normalised(frames)

    def __call__(self, frames: np.ndarray) -> np.ndarray:
        return self._normalised(frames) - self.reference

    def noise_variance(self, frames: np.ndarray, count_variance: np.ndarray) -> np.ndarray:
        norm = np.asarray(frames, dtype=float)[..., self.valid].mean(axis=-1, keepdims=True)
        return np.asarray(count_variance, dtype=float)[..., self.valid] / norm**2


@WAVEFRONT_SENSORS.register("oot_phase_contrast")
class PhaseContrastMember:
    """The sensor's configuration side."""

    Config: ClassVar[type] = PhaseContrastConfig
    sampling_key: ClassVar[str] = "wfs.pixels_across"
    type_name: ClassVar[str]
    sampling = None  # each band at its centre

    def __init__(self, settings: PhaseContrastConfig, diameter_m: float) -> None:
        self.settings = settings
        self.diameter_m = diameter_m

    @classmethod
    def from_config(cls, config: SimulationConfig) -> PhaseContrastMember:
        if config.wfs.pixels_across % 2:
            raise ConfigError("wfs.pixels_across", "must be even (a centred pupil)")
        if max(config.wfs.spectral_samples) > 1:
            raise ConfigError("wfs.spectral_samples", "the toy senses each band at its centre")
        return cls(config.wfs, config.telescope.diameter_m)

    @staticmethod
    def soapy_sampling(pupil_size: int, n_subaps: int) -> dict[str, Any]:
        """One detector pixel per phase pixel: Soapy's pupilSize (nxSubaps unused)."""
        return {"pixels_across": pupil_size}

    @property
    def n_phase(self) -> int:
        return self.settings.pixels_across

    @property
    def frame_shape(self) -> tuple[int, int]:
        return (self.n_phase, self.n_phase)

    def default_pupil(self, central_obstruction: float) -> np.ndarray:
        return circular_pupil(self.n_phase, central_obstruction)

    def build_optics(self, pupil, backend, kernels="numba", chunk_bytes=None, sampling=None):
        return PhaseContrastOptics(pupil, self.settings.wavelengths_nm)

    def build_signals(self, optics: PhaseContrastOptics, alive_mask: np.ndarray):
        return PhaseContrastSignals((optics.pupil > 0.5) & alive_mask)

    def cache_key(self) -> dict[str, Any]:
        return asdict(self.settings)

    def describe(self) -> dict[str, Any]:
        sampling = {
            "phase_px_across_pupil": self.n_phase,
            "phase_pixel_m": self.diameter_m / self.n_phase,
            "detector_frame_px": self.n_phase,
        }
        return {"sampling": sampling, "bands": [{} for _ in self.settings.wavelengths_nm]}

    def sensed_wavelengths_nm(self) -> tuple[float, ...]:
        return tuple(self.settings.wavelengths_nm)

    def sampling_fix(self, needed_pixel_m: float) -> str:
        pixels = int(np.ceil(self.diameter_m / needed_pixel_m))
        return f"Use wfs.pixels_across >= {pixels + pixels % 2}."
