"""The wavefront-sensor family: a test-only sensor runs through the whole package.

The toy below is the whole cost of a new wavefront sensor: one settings dataclass, one
member class, its optics and signal model (shared with the out-of-tree package of
``tests/out_of_tree``, which registers the same sensor through an entry point), one
``register`` call. Nothing in the
package is edited for it: the plan, the build, the calibration, the polychromatic
wrapper, the loop and ``soapy_pwfs info`` take it as they take the pyramid.

The toy is a Zernike-like phase-contrast sensor: each pupil pixel is re-imaged with
intensity ``(1 + sin(phi - <phi>)) / 2`` of its light, so the signal is linear in the
piston-free phase for small phases and the detector frame is the pupil itself.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any, ClassVar

import numpy as np
import pytest

from soapy_pwfs.assembly import config_from_dict, resolve
from soapy_pwfs.assembly.build import build
from soapy_pwfs.config.registry import WAVEFRONT_SENSORS
from soapy_pwfs.config.schema import SimulationConfig, WFSConfig, spec
from soapy_pwfs.errors import ConfigError
from soapy_pwfs.families import SensorOptics, SignalModel, WavefrontSensorMember
from soapy_pwfs.interfaces.info import derived_quantities, info_lines
from soapy_pwfs.loop import Simulation
from soapy_pwfs.optics.geometry import circular_pupil
from soapy_pwfs.physics.atmosphere import r0_at_wavelength

# the optics and signals of the out-of-tree package's sensor (importing it registers
# its own member, oot_phase_contrast, beside this one)
from tests.out_of_tree.toy_members.wfs import PhaseContrastOptics, PhaseContrastSignals

# --- the toy: settings, optics, signals, member, one registration


@dataclass(frozen=True)
class PhaseContrastConfig(WFSConfig):
    """``wfs`` keys of ``type: toy_phase_contrast``."""

    type: str = spec("toy_phase_contrast", "Wavefront sensor type.", "", registry="wfs")
    pixels_across: int = spec(24, "Phase (and detector) pixels across the pupil.", "px", ge=8)


@WAVEFRONT_SENSORS.register("toy_phase_contrast")
class PhaseContrastMember:
    """The toy's configuration side."""

    Config: ClassVar[type] = PhaseContrastConfig
    sampling_key: ClassVar[str] = "wfs.pixels_across"
    type_name: ClassVar[str]
    sampling = None  # each band at its centre

    def __init__(self, settings: PhaseContrastConfig, diameter_m: float) -> None:
        self.settings = settings
        self.diameter_m = diameter_m

    @classmethod
    def from_config(cls, config: SimulationConfig) -> PhaseContrastMember:
        if not isinstance(config.wfs, PhaseContrastConfig):
            raise ConfigError("wfs.type", "is not toy_phase_contrast")
        if config.wfs.pixels_across % 2:
            raise ConfigError("wfs.pixels_across", "must be even (a centred pupil)")
        if max(config.wfs.spectral_samples) > 1:
            raise ConfigError("wfs.spectral_samples", "the toy senses each band at its centre")
        return cls(config.wfs, config.telescope.diameter_m)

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


def toy(**sections) -> dict:
    """A small loop with the toy sensor (2 m, 1700 and 2200 nm, 20 KL modes)."""
    data = {
        "telescope": {"diameter_m": 2.0, "central_obstruction": 0.14},
        "atmosphere": {"r0_500nm_m": 0.2, "layers": [{"fraction": 1.0, "wind_speed_m_s": 5.0}]},
        "wfs": {"type": "toy_phase_contrast", "wavelengths_nm": [1700.0, 2200.0]},
        "dm": {"n_modes": 20},
        "photometry": {"photons_per_frame": [2e5, 2e5]},
        "control": {"scheme": "combined", "gain": 0.5},
        "loop": {"frames": 150, "burn_in_frames": 50},
        "output": {"save_modal_telemetry": False},
        "numerics": {"fft_planner": "estimate"},
    }
    for key, value in sections.items():
        data[key] = {**data.get(key, {}), **value}
    return data


# --- what the package does with it


def test_the_toy_satisfies_the_protocols(tmp_path):
    plan = resolve(config_from_dict(toy()))
    assert isinstance(plan.wfs, WavefrontSensorMember)
    c = build(plan, cache_dir=tmp_path)
    assert isinstance(c.optics, SensorOptics)
    assert isinstance(c.sensor.signals, SignalModel)
    assert c.sensor.n_slopes == 2 * int((c.pupil > 0.5).sum())  # two bands side by side


def test_the_toy_calibrates_a_full_rank_interaction_matrix(tmp_path):
    c = build(config_from_dict(toy()), cache_dir=tmp_path)
    assert c.interaction.shape == (c.sensor.n_slopes, 20)
    s = np.linalg.svd(c.interaction, compute_uv=False)
    assert s[-1] / s[0] > 1e-3  # every KL mode is seen
    # the phase-contrast response is linear: half the push, half the signal
    first_three = lambda commands: c.dm.opd_nm(np.pad(commands, (0, 17)))  # noqa: E731
    half = c.sensor.interaction_matrix(first_three, 3, 5.0)
    np.testing.assert_allclose(half, c.interaction[:, :3], rtol=2e-3, atol=1e-9)


def test_the_toy_closes_the_loop(tmp_path):
    """Closed loop beats the same atmosphere without correction, on the same seed.

    Measured: long-exposure Strehl 0.92 against 0.59 open, residual 78 against 504 nm.
    (With r0 = 0.12 m the sine response wraps at 1700 nm and the toy does not close:
    0.30 against 0.33, so these margins can fail.)
    """
    closed = Simulation(config_from_dict(toy()), cache_dir=tmp_path).run()
    opened = Simulation(config_from_dict(toy(control={"gain": 0.0})), cache_dir=tmp_path).run()
    assert closed.long_exposure_strehl > opened.long_exposure_strehl + 0.2
    assert np.mean(closed.residual_rms_nm[50:]) < 0.3 * np.mean(opened.residual_rms_nm[50:])


def test_the_toy_keys_are_checked_and_reported_like_the_pyramids():
    with pytest.raises(ConfigError, match=r"wfs\.pixels_across"):
        config_from_dict(toy(wfs={"pixels_across": 25}))
    with pytest.raises(ConfigError, match=r"wfs\.modulation_arcsec.*toy_phase_contrast"):
        config_from_dict(toy(wfs={"modulation_arcsec": 0.3}))  # a pyramid key, not at default
    with pytest.raises(ConfigError, match=r"frame_builder\.type"):
        config_from_dict(toy(frame_builder={"type": "fixed_count"}))  # no modulation cycle
    plan = resolve(config_from_dict(toy()))
    info = derived_quantities(plan)
    assert info["sampling"]["phase_px_across_pupil"] == 24
    text = "\n".join(info_lines(plan, info, "toy.yaml"))
    assert "sampling (toy_phase_contrast): phase_px_across_pupil 24" in text
    # r0(1700 nm) = 0.087 m on 8.3 cm pixels: 1.0 px, below the 2 px rule
    coarse = resolve(config_from_dict(toy(atmosphere={"r0_500nm_m": 0.02})))
    (line,) = coarse.warnings
    needed = int(np.ceil(2.0 / (r0_at_wavelength(0.02, 1700.0) / 2)))
    assert line.startswith("wfs.pixels_across:")
    assert f"wfs.pixels_across >= {needed + needed % 2}." in line
