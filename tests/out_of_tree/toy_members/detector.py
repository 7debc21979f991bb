"""``detector.type: oot_counter``: an ideal photon counter that dates every photon.

Each band's photons pass a gate efficiency and are counted without noise beyond
Poisson; the bands stay apart (a perfect energy sort). It declares the
``PhotonCounter`` capability (:meth:`CounterDetector.photon_stream`), so the photon
stream runs it as it runs an MKID.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any, ClassVar

import numpy as np

from soapy_pwfs.config.checks import band_widths_nm
from soapy_pwfs.config.registry import DETECTORS
from soapy_pwfs.config.schema import DetectorConfig, SimulationConfig, spec
from soapy_pwfs.detectors.photon_list import PHOTON_DTYPE


@dataclass(frozen=True)
class CounterConfig(DetectorConfig):
    """``detector`` keys of ``type: oot_counter``."""

    type: str = spec("oot_counter", "Detector type.", "", registry="detector")
    gate_efficiency: float = spec(0.8, "Fraction of arriving photons counted.", "", gt=0, le=1)


class CounterEvents:
    """Dated events of successive slices: Poisson counts, uniform arrival times."""

    def __init__(self, detector: CounterDetector, sample_period_s: float, chunk: int) -> None:
        self.detector = detector
        self.sample_period_s = sample_period_s
        self.photons_arrived = 0
        self.photons_lost_dead_time = 0

    def slice_events(self, photons, t_start_s, duration_s, rng):
        det = self.detector
        counts = rng.poisson(det.gate * np.asarray(photons, dtype=float))
        band, y, x = np.nonzero(counts)
        n = counts[band, y, x]
        self.photons_arrived += int(n.sum())
        band, y, x = (np.repeat(a, n) for a in (band, y, x))
        times = t_start_s + rng.random(band.size) * duration_s
        order = np.argsort(times, kind="stable")
        out = np.empty(band.size, dtype=PHOTON_DTYPE)
        out["time_s"] = np.floor(times[order] / self.sample_period_s) * self.sample_period_s
        out["y"], out["x"], out["band"] = y[order], x[order], band[order]
        out["wavelength_nm"] = det.band_wavelengths_nm[band[order]]
        out["measured_wavelength_nm"] = out["wavelength_nm"]
        yield out


class CounterDetector:
    """Counts = Poisson(gate x photons), every band kept."""

    dead_time_s = 0.0

    def __init__(self, shape, wavelengths_nm, widths_nm, gate: float) -> None:
        self.shape = tuple(shape)
        self.n_output_bands = len(wavelengths_nm)
        self.alive_mask = np.ones(self.shape, dtype=bool)
        self.gate = gate
        self.band_wavelengths_nm = np.asarray(wavelengths_nm, dtype=float)
        half = np.asarray(widths_nm, dtype=float) / 2
        self.band_edges_nm = np.append(
            self.band_wavelengths_nm - half, self.band_wavelengths_nm[-1] + half[-1]
        )

    def expected_counts(self, photons: np.ndarray) -> np.ndarray:
        return self.gate * np.asarray(photons, dtype=float)

    def detect(self, photons: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        return rng.poisson(self.gate * np.asarray(photons, dtype=float)).astype(float)

    def count_variance(self, counts: np.ndarray) -> np.ndarray:
        return np.asarray(counts, dtype=float)

    def photon_stream(self, sample_period_s: float, chunk_photons: int) -> CounterEvents:
        return CounterEvents(self, sample_period_s, chunk_photons)


@DETECTORS.register("oot_counter")
class CounterMember:
    Config: ClassVar[type] = CounterConfig
    separates_bands: ClassVar[bool] = True
    type_name: ClassVar[str]

    def __init__(self, settings: CounterConfig, waves, widths) -> None:
        self.settings = settings
        self.waves, self.widths = waves, widths

    @classmethod
    def from_config(cls, config: SimulationConfig) -> CounterMember:
        return cls(config.detector, config.wfs.wavelengths_nm, band_widths_nm(config))

    def build(self, shape: tuple[int, int]) -> CounterDetector:
        return CounterDetector(shape, self.waves, self.widths, self.settings.gate_efficiency)

    def check_photon_stream(self) -> None:
        """Everything it has, the stream models."""

    def cache_key(self) -> dict[str, Any]:
        return asdict(self.settings) | {"photon_noise": None}

    @property
    def linear(self) -> bool:
        return True

    @property
    def has_background(self) -> bool:
        return False

    def resolving_power_per_band(self, wavelengths_nm):
        return None

    def realism(self) -> dict[str, Any]:
        return {"gate_efficiency": self.settings.gate_efficiency}
