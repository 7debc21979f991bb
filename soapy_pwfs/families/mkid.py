"""The ``mkid`` detector type: an energy-resolving photon-counting array."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from soapy_pwfs.config.checks import band_widths_nm
from soapy_pwfs.config.registry import DETECTORS
from soapy_pwfs.config.schema import DetectorConfig, SimulationConfig, spec
from soapy_pwfs.detectors.band_confusion import band_confusion_matrix
from soapy_pwfs.detectors.count_rate import COUNT_RATE_MODELS
from soapy_pwfs.detectors.energy import (
    SpectralChannels,
    band_confusion,
    broadband_bin_edges,
    resolving_power_at,
)
from soapy_pwfs.detectors.mkid import MKIDDetector
from soapy_pwfs.errors import ConfigError
from soapy_pwfs.families.checks import frame_time_s, require_finite, settings_cache_key


@dataclass(frozen=True)
class MKIDDetectorConfig(DetectorConfig):
    """``detector`` keys of ``type: mkid``."""

    resolving_power: float = spec(
        math.inf,
        "MKID energy resolution R = E/dE at the reference wavelength (.inf: perfect).",
        "",
        gt=0,
    )
    reference_wavelength_nm: float = spec(
        1000.0, "Wavelength at which resolving_power holds.", "nm", gt=0
    )
    resolution_scaling: str = spec(
        "constant_energy_width",
        "How R varies with wavelength.",
        "",
        choices=("constant_energy_width", "constant_R", "fano"),
    )
    dead_time_us: float = spec(
        0.0, "MKID non-paralyzable dead time (measured: ~10 us).", "us", ge=0
    )
    pixel_yield: float = spec(1.0, "Fraction of working MKID pixels (typical 0.9).", "", gt=0, le=1)
    hot_pixel_fraction: float = spec(0.0, "Fraction of alive pixels that are hot.", "", ge=0, lt=1)
    hot_pixel_rate_hz: float = spec(1e4, "False count rate of a hot pixel.", "Hz", ge=0)
    dark_count_rate_hz: float = spec(0.0, "Dark count rate per pixel.", "Hz", ge=0)
    map_seed: int = spec(0, "Seed of the static dead/hot pixel maps.", "", ge=0)
    max_count_rate_hz: float = spec(
        math.inf,
        "Per-pixel count-rate limit of the readout (.inf: none); above it see count_rate_model.",
        "Hz",
        gt=0,
        since=3,
    )
    count_rate_model: str = spec(
        "cap",
        "What the readout does above max_count_rate_hz: cap (keeps at most "
        "floor(max_count_rate_hz / frame_rate_hz) events per pixel per frame, drops the "
        "rest) or non_paralyzable (busy 1 / max_count_rate_hz after each event).",
        "",
        choices=COUNT_RATE_MODELS,
        since=3,
    )


@DETECTORS.register("mkid")
class MKIDMember:
    """MKID settings of a configuration, and the :class:`MKIDDetector` they make."""

    Config: ClassVar[type] = MKIDDetectorConfig
    separates_bands: ClassVar[bool] = True
    type_name: ClassVar[str]

    def __init__(
        self,
        settings: MKIDDetectorConfig,
        wavelengths_nm: tuple[float, ...],
        frame_time_s: float,
        band_widths_nm: tuple[float, ...] | None = None,
    ) -> None:
        self.settings = settings
        self.wavelengths_nm = tuple(wavelengths_nm)
        self.frame_time_s = frame_time_s
        # Bins of finite width: photons near a bin edge are confused (docs/model_choices.md).
        self.band_widths_nm = None if band_widths_nm is None else tuple(band_widths_nm)

    @classmethod
    def from_config(cls, config: SimulationConfig) -> MKIDMember:
        """Settings checked beyond the schema's bounds (what the detector would refuse)."""
        det = config.detector
        if not isinstance(det, MKIDDetectorConfig):
            raise ConfigError("detector.type", f"is {det.type!r}, not 'mkid'")
        for key, fix in (
            ("reference_wavelength_nm", "give a wavelength in nm"),
            ("dead_time_us", "use 0 for no dead time"),
            ("hot_pixel_rate_hz", "give a rate in Hz"),
            ("dark_count_rate_hz", "use 0 for no dark counts"),
        ):
            require_finite(f"detector.{key}", getattr(det, key), fix)
        return cls(det, config.wfs.wavelengths_nm, frame_time_s(config), band_widths_nm(config))

    def build(
        self, shape: tuple[int, int], channels: SpectralChannels | None = None
    ) -> MKIDDetector:
        """The detector; its static pixel maps are drawn from ``map_seed``.

        ``channels``: the true spectra of the wavelength samples it receives (then each
        photon's true wavelength is drawn from its sample's sub-interval and the band
        confusion follows from them); None: one channel per band, flat per nm.
        """
        s = self.settings
        qe = s.quantum_efficiency
        return MKIDDetector(
            shape,
            self.wavelengths_nm,
            self.frame_time_s,
            resolving_power=s.resolving_power,
            reference_wavelength_nm=s.reference_wavelength_nm,
            resolution_scaling=s.resolution_scaling,
            band_widths_nm=self.band_widths_nm if channels is None else None,
            channels=channels,
            dead_time_us=s.dead_time_us,
            pixel_yield=s.pixel_yield,
            quantum_efficiency=qe[0] if len(set(qe)) == 1 else list(qe),
            hot_pixel_fraction=s.hot_pixel_fraction,
            hot_pixel_rate_hz=s.hot_pixel_rate_hz,
            dark_count_rate_hz=s.dark_count_rate_hz,
            rng=np.random.default_rng(s.map_seed),
            max_count_rate_hz=s.max_count_rate_hz,
            count_rate_model=s.count_rate_model,
        )

    def cache_key(self) -> dict[str, Any]:
        """Every setting but photon noise (calibration is noiseless)."""
        # The widths set the band confusion; "confusion" names its model, so entries
        # made with the centre-only model (before widths counted) are never reused.
        key = settings_cache_key(self.settings) | {
            "photon_noise": None,
            "band_widths_nm": self.band_widths_nm,
            "confusion": "in_band_flat_per_nm",
        }
        if not self.linear:
            # Dead time and false counts act per frame: the frame time shapes the matrix.
            key["frame_time_s"] = self.frame_time_s
        return key

    @property
    def linear(self) -> bool:
        """No dead time, no false counts, no count-rate limit: counts are proportional
        to flux."""
        s = self.settings
        return (
            s.dead_time_us == 0
            and s.dark_count_rate_hz == 0
            and s.hot_pixel_fraction == 0
            and math.isinf(s.max_count_rate_hz)
        )

    @property
    def has_background(self) -> bool:
        """Counts without light: dark counts or hot pixels."""
        s = self.settings
        return s.dark_count_rate_hz > 0 or s.hot_pixel_fraction > 0

    def band_confusion(self, channels: SpectralChannels | None = None) -> list[list[float]]:
        """The band-confusion matrix (rows = true band, columns = measured bin; a row
        sums to 1 minus what falls outside every bin), from the true spectra
        ``channels`` of the wavelength samples or, without, flat per nm in each band."""
        s = self.settings
        if channels is not None:
            edges = broadband_bin_edges(*channels.band_ranges_nm())
            matrix = band_confusion(
                channels, edges, s.resolving_power, s.reference_wavelength_nm, s.resolution_scaling
            )
        else:
            matrix = band_confusion_matrix(
                self.wavelengths_nm,
                None,
                s.resolving_power,
                s.reference_wavelength_nm,
                s.resolution_scaling,
                self.band_widths_nm,
            )
        return np.asarray(matrix).tolist()

    def check_photon_stream(self) -> None:
        """The stream has no model of the readout's count-rate limit (the frame model
        applies it): a finite ``max_count_rate_hz`` is refused with it."""
        if math.isfinite(self.settings.max_count_rate_hz):
            raise ConfigError(
                "detector.max_count_rate_hz",
                "the photon stream has no model of the readout's count-rate limit yet (the "
                "frame model applies it): use .inf with the stream, or frame_builder.type: "
                "fixed_exposure with stream: false",
            )

    def realism(self) -> dict[str, Any]:
        """Yield, dead time, the readout's limit, false counts and R at its reference."""
        s = self.settings
        return {
            "pixel_yield": s.pixel_yield,
            "dead_time_us": s.dead_time_us,
            "max_count_rate_hz": None if math.isinf(s.max_count_rate_hz) else s.max_count_rate_hz,
            "count_rate_model": s.count_rate_model if math.isfinite(s.max_count_rate_hz) else None,
            "dark_count_rate_hz": s.dark_count_rate_hz,
            "hot_pixel_fraction": s.hot_pixel_fraction,
            "resolving_power": s.resolving_power,
            "reference_wavelength_nm": s.reference_wavelength_nm,
        }

    def resolving_power_per_band(self, wavelengths_nm: tuple[float, ...]) -> list[float]:
        """R at each band centre."""
        s = self.settings
        return [
            float(
                resolving_power_at(
                    w, s.resolving_power, s.reference_wavelength_nm, s.resolution_scaling
                )
            )
            for w in wavelengths_nm
        ]
