"""Component families: registries, exact-key errors, test-only members, the seams.

The toy members below are the whole cost of a new detector or reconstructor: one
class with its settings and ``from_config``, one ``register`` call. Nothing in the
package is edited for them.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import ClassVar

import numpy as np
import pytest

from soapy_pwfs.assembly import config_from_dict, resolve
from soapy_pwfs.assembly.build import build, calibration_inputs
from soapy_pwfs.config import dump_config
from soapy_pwfs.config.docs import configuration_markdown
from soapy_pwfs.config.schema import DetectorConfig, spec
from soapy_pwfs.detectors.ccd import CCDDetector
from soapy_pwfs.detectors.mkid import MKIDDetector
from soapy_pwfs.errors import ConfigError
from soapy_pwfs.families import (
    BAND_REDUCTIONS,
    DETECTORS,
    RECONSTRUCTORS,
    BandReduction,
    Detector,
    DetectorMember,
    Reconstructor,
    detector_member,
)
from soapy_pwfs.families.band_reductions import SeparateBands, SingleBand, SummedBands
from soapy_pwfs.families.reconstructors import (
    MMSEReconstructor,
    SVDReconstructor,
    WeightedReconstructor,
)
from soapy_pwfs.families.schemes import PAPER_SCHEMES, control_scheme, make_scheme
from soapy_pwfs.loop import Simulation
from tests.helpers import small
from tests.out_of_tree.toy_members.reconstructor import (
    TikhonovReconstructor as OutOfTreeTikhonov,
)

TINY = small(
    wfs={"detector_pupil_px": 8, "modulation_arcsec": 0.3},
    dm={"n_modes": 12},
    photometry={"photons_per_frame": [1e6]},
    loop={"frames": 12, "burn_in_frames": 4},
    numerics={"cache": False, "fft_planner": "estimate"},
)


def error_for(data: dict) -> ConfigError:
    with pytest.raises(ConfigError) as info:
        config_from_dict(data)
    return info.value


# --- a test-only detector: one settings dataclass, one member class, one registration


@dataclass(frozen=True)
class GainDetectorConfig(DetectorConfig):
    """``detector`` keys of ``type: toy_gain``."""

    type: str = spec("toy_gain", "Detector type.", "", registry="detector")
    gain_e_per_photon: float = spec(2.0, "Electrons per detected photon.", "e-", gt=0)


class GainDetector:
    """Counts = gain x Poisson(photons), every band kept (an ideal multiplying array)."""

    def __init__(self, shape: tuple[int, int], n_bands: int, gain: float) -> None:
        self.shape = shape
        self.n_output_bands = n_bands
        self.alive_mask = np.ones(shape, dtype=bool)
        self.gain = gain

    def expected_counts(self, photons: np.ndarray) -> np.ndarray:
        return self.gain * np.asarray(photons, dtype=float)

    def detect(self, photons: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        return self.gain * rng.poisson(photons).astype(float)

    def count_variance(self, counts: np.ndarray) -> np.ndarray:
        return self.gain * np.asarray(counts, dtype=float)  # gain^2 x Poisson(counts / gain)


class GainMember:
    Config: ClassVar[type] = GainDetectorConfig
    separates_bands: ClassVar[bool] = True
    type_name: ClassVar[str]

    def __init__(self, settings: GainDetectorConfig, n_bands: int) -> None:
        self.settings = settings
        self.n_bands = n_bands

    @classmethod
    def from_config(cls, config) -> GainMember:
        if config.detector.gain_e_per_photon > 100:
            raise ConfigError("detector.gain_e_per_photon", "must be <= 100 (a toy limit)")
        return cls(config.detector, len(config.wfs.wavelengths_nm))

    def build(self, shape: tuple[int, int]) -> GainDetector:
        return GainDetector(shape, self.n_bands, self.settings.gain_e_per_photon)

    def cache_key(self) -> dict:
        return asdict(self.settings) | {"photon_noise": None}

    @property
    def linear(self) -> bool:
        return True

    @property
    def has_background(self) -> bool:
        return False

    def resolving_power_per_band(self, wavelengths_nm):
        return None

    def realism(self) -> dict:
        return {"gain_e_per_photon": self.settings.gain_e_per_photon}


# --- a test-only reconstructor: Tikhonov-regularised least squares (the out-of-tree
# package's, registered here under a name of its own)


class TikhonovReconstructor(OutOfTreeTikhonov):
    """``(H^T H + alpha s_max^2 I)^-1 H^T``."""


@pytest.fixture
def toy_members():
    DETECTORS.register("toy_gain")(GainMember)
    RECONSTRUCTORS.register("toy_tikhonov")(TikhonovReconstructor)
    yield
    DETECTORS.unregister("toy_gain")
    RECONSTRUCTORS.unregister("toy_tikhonov")


def test_a_registered_toy_detector_runs_through_build_and_the_loop(toy_members):
    toy = config_from_dict({**TINY, "detector": {"type": "toy_gain", "gain_e_per_photon": 3.0}})
    ideal = config_from_dict(TINY)  # MKID, R = inf, no dead time: counts = photons
    assert type(toy.detector) is GainDetectorConfig
    components = build(toy)
    reference = build(ideal)
    assert isinstance(components.detector, GainDetector)
    assert isinstance(components.detector, Detector)
    # the sensor saw the toy's counts: three times the ideal photon counter's
    np.testing.assert_allclose(
        components.sensor.reference_frames, 3.0 * reference.sensor.reference_frames, rtol=1e-12
    )
    # global normalisation divides the gain out of the slopes
    np.testing.assert_allclose(components.interaction, reference.interaction, atol=1e-9)
    assert calibration_inputs(components.plan)["detector"]["gain_e_per_photon"] == pytest.approx(
        3.0
    )
    result = Simulation(toy, components).run()
    assert len(result.strehl) == 12 and np.all(np.isfinite(result.strehl))
    # its own keys are checked with its own bounds and messages, naming the exact key
    assert error_for({"detector": {"type": "toy_gain", "gain_e_per_photon": 0}}).key == (
        "detector.gain_e_per_photon"
    )
    assert error_for({"detector": {"type": "toy_gain", "gain_e_per_photon": 500}}).key == (
        "detector.gain_e_per_photon"
    )
    err = error_for({"detector": {"type": "toy_gain", "dead_time_us": 10.0}})
    assert err.key == "detector.dead_time_us" and "type: mkid" in str(err)
    # a plug-in is not part of the generated reference
    assert "toy_gain" not in configuration_markdown()


def test_an_unregistered_type_is_a_one_line_error():
    err = error_for({"detector": {"type": "toy_gain"}})
    assert err.key == "detector.type" and "mkid" in str(err)
    assert error_for({"control": {"reconstructor": "toy_tikhonov"}}).key == "control.reconstructor"


def test_a_registered_toy_reconstructor_makes_the_control_matrix(toy_members):
    config = config_from_dict(
        {
            **TINY,
            "wfs": {**TINY["wfs"], "wavelengths_nm": [1000.0, 1700.0]},
            "photometry": {"photons_per_frame": [1e6]},
            "control": {"reconstructor": "toy_tikhonov"},
        }
    )
    assert config.control.scheme is None  # not one of the paper's pairs
    components = build(config)
    assert isinstance(components.sensor.reduction, SeparateBands)  # the default
    assert components.plan.scheme.name == "separate+toy_tikhonov"
    h = components.interaction
    s0 = np.linalg.svd(h, compute_uv=False)[0]
    expected = np.linalg.solve(h.T @ h + 1e-2 * s0**2 * np.eye(h.shape[1]), h.T)
    np.testing.assert_allclose(components.control.matrix, expected, rtol=1e-10, atol=1e-14)
    # regularised: not the pseudo-inverse the svd reconstructor gives
    assert not np.allclose(components.control.matrix, np.linalg.pinv(h), rtol=1e-3)
    err = error_for({"control": {"scheme": "combined", "reconstructor": "toy_tikhonov"}})
    assert err.key == "control.reconstructor" and "contradicts control.scheme" in str(err)


# --- the seams


def test_components_satisfy_the_protocols():
    assert isinstance(MKIDDetector((2, 2), [1000.0, 1700.0], 1e-3), Detector)
    assert isinstance(CCDDetector((2, 2), 1e-3), Detector)
    for reduction in (SingleBand(0), SummedBands(), SeparateBands()):
        assert isinstance(reduction, BandReduction)
    for reconstructor in (SVDReconstructor(), WeightedReconstructor(), MMSEReconstructor()):
        assert isinstance(reconstructor, Reconstructor)
    for data in ({}, {"detector": {"type": "ccd"}, "control": {"scheme": "summed"}}):
        assert isinstance(detector_member(config_from_dict(data)), DetectorMember)
    assert set(DETECTORS.names()) >= {"mkid", "ccd"}
    assert set(BAND_REDUCTIONS.names()) == {"single", "summed", "separate"}
    assert set(RECONSTRUCTORS.names()) >= {"svd", "weighted", "mmse"}


# --- schemes = band reduction x reconstructor


@pytest.mark.parametrize("scheme", sorted(PAPER_SCHEMES))
def test_each_paper_scheme_is_its_pair(scheme):
    two = {"wfs": {"wavelengths_nm": [1000.0, 1700.0]}}
    by_name = control_scheme(config_from_dict({**two, "control": {"scheme": scheme}}))
    reduction, reconstructor = PAPER_SCHEMES[scheme]
    parts = {"band_reduction": reduction, "reconstructor": reconstructor}
    by_parts = control_scheme(config_from_dict({**two, "control": parts}))
    both = control_scheme(config_from_dict({**two, "control": {"scheme": scheme, **parts}}))
    assert by_name == by_parts == both
    assert by_name.name == scheme
    assert by_name.reduction.type_name == reduction
    assert by_name.reconstructor.type_name == reconstructor
    legacy = make_scheme(scheme, 0, 2)
    assert (legacy.name, legacy.noise_weighted) == (scheme, by_name.noise_weighted)


def test_conflicting_and_new_pairs():
    err = error_for({"control": {"scheme": "single", "band_reduction": "summed"}})
    assert err.key == "control.band_reduction" and "single" in str(err)
    err = error_for({"control": {"scheme": "weighted", "reconstructor": "svd"}})
    assert err.key == "control.reconstructor"
    # a pair the paper did not name is allowed, and round-trips through the dump
    config = config_from_dict({"control": {"band_reduction": "summed", "reconstructor": "mmse"}})
    scheme = control_scheme(config)
    assert scheme.name == "summed+mmse" and scheme.noise_weighted
    import yaml

    again = config_from_dict(yaml.safe_load(dump_config(config)))
    assert control_scheme(again) == scheme
    # a CCD cannot keep bands apart, whichever key asked for it
    ccd = {"detector": {"type": "ccd"}, "wfs": {"wavelengths_nm": [1000.0, 1700.0]}}
    assert error_for({**ccd, "control": {"band_reduction": "separate"}}).key == (
        "control.band_reduction"
    )
    assert error_for({**ccd, "control": {"scheme": "weighted"}}).key == "control.scheme"


def test_the_calibration_key_asks_the_band_reduction():
    two = {"wfs": {"wavelengths_nm": [1000.0, 1700.0]}}

    def reduction(control):
        return calibration_inputs(resolve(config_from_dict({**two, "control": control})))[
            "reduction"
        ]

    assert reduction({"scheme": "combined"}) == ["all"] == reduction({"scheme": "mmse"})
    assert reduction({"scheme": "summed"}) == ["summed"]
    assert reduction({"scheme": "single", "band": 1}) == ["single", 1]
    assert reduction({"band_reduction": "summed", "reconstructor": "weighted"}) == ["summed"]


def test_the_frame_time_enters_the_calibration_key_only_when_counts_are_not_linear():
    """Dead time acts per frame: the matrix of a non-linear MKID depends on the frame
    time even at a fixed photons-per-frame, so a cached one must not be reused."""

    def key(detector, rate_hz):
        cfg = config_from_dict(
            small(
                detector=detector,
                loop={"frame_rate_hz": rate_hz},
                photometry={"photons_per_frame": [1.0e4]},
            )
        )
        return calibration_inputs(resolve(cfg))

    linear = {"type": "mkid", "dead_time_us": 0.0}
    dead = {"type": "mkid", "dead_time_us": 10.0}
    assert key(linear, 1000.0) == key(linear, 500.0)
    assert key(dead, 1000.0) != key(dead, 500.0)
    assert key(dead, 1000.0) == key(dead, 1000.0)


# --- one detector section, each type owning its keys


def test_keys_of_another_detector_type():
    # at the other type's default (as shipped files and older dumps write them): accepted
    config = config_from_dict({"detector": {"type": "mkid", "read_noise_e": 0.0}})
    assert not hasattr(config.detector, "read_noise_e")
    err = error_for({"detector": {"type": "mkid", "read_noise_e": 2.0}})
    assert err.key == "detector.read_noise_e"
    assert "detector.type: ccd" in str(err)
    ccd = {"type": "ccd", "resolving_power": 30.0}
    err = error_for({"detector": ccd, "control": {"scheme": "summed"}})
    assert err.key == "detector.resolving_power" and "detector.type: mkid" in str(err)
    # a real typo is still a typo, with a suggestion
    err = error_for({"detector": {"type": "ccd", "read_nosie_e": 1.0}})
    assert err.key == "detector.read_nosie_e" and "read_noise_e" in str(err)


INF = float("inf")


@pytest.mark.parametrize(
    ("detector", "key"),
    [
        ({"dead_time_us": INF}, "detector.dead_time_us"),
        ({"hot_pixel_rate_hz": INF}, "detector.hot_pixel_rate_hz"),
        ({"dark_count_rate_hz": INF}, "detector.dark_count_rate_hz"),
        ({"reference_wavelength_nm": INF}, "detector.reference_wavelength_nm"),
        ({"type": "ccd", "read_noise_e": INF}, "detector.read_noise_e"),
    ],
)
def test_what_a_detector_refuses_is_refused_at_load_with_its_key(detector, key):
    # before: a ValueError from the constructor at build time, reported as 'detector'
    assert error_for({"detector": detector, "control": {"scheme": "summed"}}).key == key


def test_a_member_that_checks_less_still_gets_its_exact_key(toy_members, monkeypatch):
    def refuse(self, shape):
        raise ValueError("gain_e_per_photon must be a power of two (got 3.0)")

    monkeypatch.setattr(GainMember, "build", refuse)
    config = config_from_dict({**TINY, "detector": {"type": "toy_gain", "gain_e_per_photon": 3}})
    with pytest.raises(ConfigError) as info:
        build(config)
    assert info.value.key == "detector.gain_e_per_photon"


# --- one value or one per band, resolved once at load


def test_one_value_lists_are_repeated_per_band_at_load():
    config = config_from_dict(
        {
            "wfs": {
                "wavelengths_nm": [800.0, 1200.0, 1700.0],
                "bandwidths_nm": [50.0],
                "modulation_points": [16],
                "oversampling": 4,
            },
            "detector": {"quantum_efficiency": [0.8]},
            "photometry": {"photons_per_frame": [1e5]},
        }
    )
    assert config.wfs.bandwidths_nm == (50.0, 50.0, 50.0)
    assert config.wfs.modulation_points == (16, 16, 16)
    assert config.detector.quantum_efficiency == (0.8, 0.8, 0.8)
    assert config.photometry.photons_per_frame == (1e5, 1e5, 1e5)
    assert config.wfs.bandwidths_nm is not None
    err = error_for(
        {"wfs": {"wavelengths_nm": [800.0, 1700.0]}, "detector": {"quantum_efficiency": [1, 1, 1]}}
    )
    assert err.key == "detector.quantum_efficiency" and "2 bands" in str(err)


def test_the_no_signal_warning_asks_the_member_about_background():
    """Dark counts drive a starless loop: the warning says so only when the member has them."""

    def warning(detector):
        cfg = config_from_dict(small(detector=detector, photometry={"magnitude": 30.0}))
        (line,) = resolve(cfg).warnings
        return line

    assert "dark and hot-pixel" in warning({"type": "mkid", "dark_count_rate_hz": 100.0})
    assert "dark and hot-pixel" not in warning({"type": "mkid"})
    assert "dark and hot-pixel" not in warning({"type": "ccd"})
