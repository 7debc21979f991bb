"""One source for every default: a schema key's default is the default of the
constructor parameter it feeds, so a component made in Python without a
configuration behaves as the configuration's default would.

Each row names the schema key, the callable its value is passed to and the
parameter; ``inspect.signature`` reads the constructor's default. A parameter with
no default (required) cannot disagree and is accepted.
"""

from __future__ import annotations

import dataclasses
import inspect
import math

import pytest

from soapy_pwfs.config.schema import SimulationConfig
from soapy_pwfs.control.integrator import Integrator
from soapy_pwfs.control.modal_gains import ModalGainOptimizer
from soapy_pwfs.control.og_estimator import BandOpticalGainEstimator
from soapy_pwfs.control.reconstructor import svd_control_matrix
from soapy_pwfs.detectors.ccd import CCDDetector
from soapy_pwfs.detectors.integrating import IntegratingArray
from soapy_pwfs.detectors.mkid import MKIDDetector
from soapy_pwfs.detectors.photon_stream import PhotonStream
from soapy_pwfs.families import DETECTORS
from soapy_pwfs.families.pyramid import pyramid_sensor
from soapy_pwfs.families.reconstructors import SVDReconstructor
from soapy_pwfs.optics.fft import _PLANNER_FLAGS, FFTBackend
from soapy_pwfs.optics.geometry import circular_pupil, make_geometry
from soapy_pwfs.optics.polychromatic import PolychromaticPyramid
from soapy_pwfs.optics.pyramid import default_modulation_points
from soapy_pwfs.physics.atmosphere import Atmosphere
from soapy_pwfs.physics.photometry import photons_per_frame
from soapy_pwfs.physics.science import ScienceCamera


def _identity(value):
    return value


def _one_for_all(value):
    # a per-band list of one value feeds a scalar parameter
    return value[0] if isinstance(value, tuple) and len(value) == 1 else value


#: (schema key, callable, parameter, schema value -> parameter value)
FEEDS = [
    ("detector[mkid].resolving_power", MKIDDetector, "resolving_power", _identity),
    ("detector[mkid].reference_wavelength_nm", MKIDDetector, "reference_wavelength_nm", _identity),
    ("detector[mkid].resolution_scaling", MKIDDetector, "resolution_scaling", _identity),
    ("detector[mkid].dead_time_us", MKIDDetector, "dead_time_us", _identity),
    ("detector[mkid].pixel_yield", MKIDDetector, "pixel_yield", _identity),
    ("detector[mkid].quantum_efficiency", MKIDDetector, "quantum_efficiency", _one_for_all),
    ("detector[mkid].hot_pixel_fraction", MKIDDetector, "hot_pixel_fraction", _identity),
    ("detector[mkid].hot_pixel_rate_hz", MKIDDetector, "hot_pixel_rate_hz", _identity),
    ("detector[mkid].dark_count_rate_hz", MKIDDetector, "dark_count_rate_hz", _identity),
    ("detector[mkid].max_count_rate_hz", MKIDDetector, "max_count_rate_hz", _identity),
    ("detector[mkid].count_rate_model", MKIDDetector, "count_rate_model", _identity),
    ("detector[ccd].read_noise_e", CCDDetector, "read_noise_e", _identity),
    ("detector[emccd].read_noise_e", IntegratingArray, "read_noise_e", _identity),
    ("detector[emccd].dark_current_e_s", IntegratingArray, "dark_current_e_s", _identity),
    ("detector[eapd].background_e_s", IntegratingArray, "background_e_s", _identity),
    ("detector[cmos].read_noise_e", IntegratingArray, "read_noise_e", _identity),
    ("detector[ccd].quantum_efficiency", CCDDetector, "quantum_efficiency", _one_for_all),
    ("detector.photon_noise", pyramid_sensor, "photon_noise", _identity),
    ("atmosphere.interpolation_order", Atmosphere, "interpolation_order", _identity),
    ("wfs.normalisation", pyramid_sensor, "normalisation", _identity),
    ("wfs.valid_threshold", pyramid_sensor, "valid_threshold", _identity),
    ("wfs.method", PolychromaticPyramid, "method", _identity),
    ("wfs.focal_sampling", make_geometry, "focal_sampling", _identity),
    ("wfs.pupil_edge", circular_pupil, "edge", _identity),
    (
        "wfs.modulation_spacing_lambda_over_d",
        default_modulation_points,
        "spacing_lambda_over_d",
        _identity,
    ),
    ("wfs.modulation_points", PolychromaticPyramid, "n_modulation_points", _identity),
    ("numerics.kernels", PolychromaticPyramid, "kernels", _identity),
    ("numerics.chunk_mib", PolychromaticPyramid, "chunk_bytes", lambda mib: int(mib * 2**20)),
    ("numerics.precision", FFTBackend, "precision", _identity),
    ("numerics.threads", FFTBackend, "threads", _identity),
    ("numerics.fft_planner", FFTBackend, "planner", _identity),
    ("science.wavelength_nm", ScienceCamera, "wavelength_nm", _identity),
    ("science.padding", ScienceCamera, "padding", _identity),
    ("control.delay_frames", Integrator, "delay_frames", _identity),
    ("control.leak", Integrator, "leak", _identity),
    ("control.gain", Integrator, "gain", _identity),
    ("control.gain", ModalGainOptimizer, "bootstrap_gain", _identity),
    ("control.delay_frames", ModalGainOptimizer, "delay_frames", _identity),
    ("control.leak", ModalGainOptimizer, "leak", _identity),
    ("control.gain_bootstrap_frames", ModalGainOptimizer, "bootstrap_frames", _identity),
    ("control.gain_update_frames", ModalGainOptimizer, "update_frames", _identity),
    ("control.gain_modulus_margin", ModalGainOptimizer, "modulus_margin", _identity),
    ("control.gain_mode_pooling", ModalGainOptimizer, "mode_pooling", _identity),
    ("control.svd_truncate_count", svd_control_matrix, "truncate_count", _identity),
    ("control.svd_rcond", svd_control_matrix, "rcond", _identity),
    ("control.svd_truncate_count", SVDReconstructor, "truncate_count", _identity),
    ("control.svd_rcond", SVDReconstructor, "rcond", _identity),
    ("control.inverse", SVDReconstructor, "inverse", _identity),
    (
        "control.optical_gain_time_constant_frames",
        BandOpticalGainEstimator,
        "time_constant_frames",
        _identity,
    ),
    ("control.optical_gain_mode_pooling", BandOpticalGainEstimator, "mode_pooling", _identity),
    ("photometry.throughput", photons_per_frame, "throughput", _identity),
    ("photometry.reference_band", photons_per_frame, "reference_band", _identity),
    ("photometry.temperature_k", photons_per_frame, "temperature_k", _identity),
    ("frame_builder.sample_period_us", PhotonStream, "sample_period_s", lambda us: us * 1e-6),
    ("frame_builder.chunk_photons", PhotonStream, "chunk_photons", _identity),
    # required parameters: nothing to disagree with, listed so the census below is complete
    ("telescope.diameter_m", PolychromaticPyramid, "diameter_m", _identity),
    ("atmosphere.r0_500nm_m", Atmosphere, "r0_500nm_m", _identity),
    ("atmosphere.L0_m", Atmosphere, "L0_m", _identity),
    ("atmosphere.layers", Atmosphere, "layers", _identity),
    ("wfs.wavelengths_nm", PolychromaticPyramid, "wavelengths_nm", _identity),
    ("wfs.modulation_arcsec", PolychromaticPyramid, "modulation_arcsec", _identity),
    ("wfs.detector_pupil_px", make_geometry, "detector_pupil_px", _identity),
    ("wfs.pupil_separation_px", make_geometry, "pupil_separation_px", _identity),
    ("wfs.oversampling", make_geometry, "oversampling", _identity),
    ("photometry.magnitude", photons_per_frame, "magnitude", _identity),
    ("photometry.model", photons_per_frame, "model", _identity),
    ("dm.n_modes", Integrator, "n_modes", _identity),
]

#: Keys whose value reaches a parameter with another meaning of "default", and why
#: they are not aligned (aligning would change what existing calls compute).
NOT_FEEDS = {
    "telescope.central_obstruction": "circular_pupil / photons_per_frame default to the "
    "unobstructed aperture (0) as generic geometry; build always passes the telescope's",
    "loop.burn_in_frames": "ScienceCamera records every frame unless told (0); the loop's "
    "100 is a run policy",
    "control.optical_gain_compensation": "'none' means no GainCompensation is made at all",
    "dispersion.reference_wavelength_nm": "the prism's registration wavelength, not the "
    "MKID's resolving-power reference of the same name",
    "control.scheme": "pyramid_sensor's reduction defaults to the combined scheme's "
    "(separate bands) for several bands and to the band alone for one",
}


def _schema_default(key: str):
    """Default of a dotted schema key; ``section[type].key`` for a family member."""
    section, name = key.split(".")
    if "[" in section:
        family_section, member = section[:-1].split("[")
        assert family_section == "detector"
        cls = DETECTORS.get(member).Config
    else:
        hints = {f.name: f for f in dataclasses.fields(SimulationConfig)}
        cls = hints[section].default_factory().__class__
    field = {f.name: f for f in dataclasses.fields(cls)}[name]
    if field.default is not dataclasses.MISSING:
        return field.default
    return field.default_factory()


def _same(a, b) -> bool:
    if isinstance(a, float) and isinstance(b, float) and math.isinf(a):
        return a == b
    return (a == b and type(a) is type(b)) or (a == b and {type(a), type(b)} <= {int, float})


@pytest.mark.parametrize(("key", "target", "parameter", "convert"), FEEDS)
def test_schema_default_is_the_constructor_default(key, target, parameter, convert):
    signature = inspect.signature(target)
    assert parameter in signature.parameters, f"{target.__qualname__} has no {parameter}"
    default = signature.parameters[parameter].default
    if default is inspect.Parameter.empty:
        return  # required: the configuration's value is the only one
    expected = convert(_schema_default(key))
    assert _same(expected, default), (
        f"{key} defaults to {expected!r} but {target.__qualname__}({parameter}=...) to {default!r}"
    )


def test_every_schema_key_with_a_parameter_is_listed():
    # a key and a parameter with the same name are a feed that must be in FEEDS
    listed = {row[0].replace("[mkid]", "").replace("[ccd]", "") for row in FEEDS}
    params = set()
    for _, target, _, _ in FEEDS:
        params |= set(inspect.signature(target).parameters)
    for f in dataclasses.fields(SimulationConfig):
        if not f.metadata.get("section"):
            continue
        section = f.default_factory()
        for leaf in dataclasses.fields(section):
            key = f"{f.name}.{leaf.name}"
            if leaf.name in params and key not in NOT_FEEDS:
                assert key in listed, f"{key} feeds a parameter of the same name: list it"


def test_every_schema_fft_planner_is_one_the_backend_accepts():
    meta = {f.name: f for f in dataclasses.fields(SimulationConfig().numerics.__class__)}
    assert set(meta["fft_planner"].metadata["choices"]) <= set(_PLANNER_FLAGS)
