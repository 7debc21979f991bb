"""Focal-sampling, pupil-edge and modulation-spacing options, and the accuracy profile."""

from __future__ import annotations

import numpy as np
import pytest

from soapy_pwfs.assembly import config_from_dict
from soapy_pwfs.errors import ConfigError, ParameterError
from soapy_pwfs.optics import Pyramid, SlopeComputer, circular_pupil, make_geometry
from soapy_pwfs.optics.fft import FFTBackend
from soapy_pwfs.optics.pyramid import default_modulation_points
from soapy_pwfs.optics.slopes import valid_pixel_map


def test_grey_pupil_area_matches_the_annulus_and_binary_is_unchanged():
    n, obs = 40, 0.14
    grey = circular_pupil(n, obs, edge="grey")
    exact = np.pi / 4 * n**2 * (1 - obs**2)
    assert abs(grey.sum() / exact - 1) < 2e-3
    binary = circular_pupil(n, obs)
    # the staircase of the binary pupil misses the area by more than the grey one
    assert abs(binary.sum() / exact - 1) > abs(grey.sum() / exact - 1)
    coords = np.arange(n) + 0.5 - n / 2
    radius = np.hypot(coords[:, None], coords[None, :]) / (n / 2)
    assert np.array_equal(binary, ((radius <= 1) & (radius >= obs)).astype(float))
    # grey only differs on edge pixels, and is symmetric like the binary pupil
    assert np.all((grey == binary) | ((grey > 0) & (grey < 1)))
    assert np.allclose(grey, grey[::-1]) and np.allclose(grey, grey.T)
    with pytest.raises(ParameterError) as err:
        circular_pupil(n, obs, edge="soft")
    assert err.value.parameter == "pupil_edge"


def test_focal_sampling_pads_the_grid_without_moving_the_pupils():
    base = make_geometry(40, 2, 4)
    padded = make_geometry(40, 2, 4, focal_sampling=4.4)
    assert base.focal_px_per_lambda_over_d == pytest.approx(2.2)
    assert padded.focal_px_per_lambda_over_d >= 4.4
    assert padded.fft_size == 352
    # pupil images keep their distance from the centre; the frame only gains margin
    assert padded.pupil_shift_phase_px == base.pupil_shift_phase_px
    offset = (padded.detector_size_px - base.detector_size_px) // 2
    for sign in (-1, 1):
        assert padded.detector_start(sign) - offset == base.detector_start(sign)
    assert make_geometry(40, 2, 4, focal_sampling=1.0) == base
    with pytest.raises(ParameterError):
        make_geometry(40, 2, 4, focal_sampling=-1.0)


def test_padded_focal_plane_gives_the_same_pupil_images_to_a_few_percent():
    """Padding refines the same continuous model: the slopes move by little."""
    backend = FFTBackend(precision="double")
    n = 20
    rng = np.random.default_rng(3)
    slopes = []
    for f in (None, 4.4):
        g = make_geometry(n // 2, 2, 4, focal_sampling=f)
        pyr = Pyramid(1700.0, 8.0, 0.16, g, backend=backend)
        sc = SlopeComputer(g, valid_pixel_map(pyr.pupil, g))
        sc.set_reference(pyr.intensity(np.zeros((n, n))))
        if f is None:
            opd = 40.0 * np.cumsum(rng.standard_normal((n, n)), axis=1) / n
        slopes.append(sc(pyr.intensity(opd)))
    rel = np.linalg.norm(slopes[1] - slopes[0]) / np.linalg.norm(slopes[1])
    assert 1e-4 < rel < 0.1


def test_modulation_spacing_rule():
    assert default_modulation_points(6.21) == 40
    assert default_modulation_points(6.21, 1.0) == 40
    assert default_modulation_points(6.21, 0.25) == 160
    assert default_modulation_points(1.83, 0.25) == 48
    with pytest.raises(ParameterError):
        default_modulation_points(1.0, 0.0)


def test_accuracy_profile_fills_unset_keys_and_keeps_explicit_ones():
    from soapy_pwfs.config.profiles import NUMERICS_PROFILES
    from soapy_pwfs.interfaces.info import derived_quantities

    default = config_from_dict({"wfs": {"wavelengths_nm": [500, 1700]}})
    assert default.wfs.focal_sampling is None and default.wfs.pupil_edge == "binary"
    acc = config_from_dict(
        {"wfs": {"wavelengths_nm": [500, 1700]}, "numerics": {"profile": "accuracy"}}
    )
    for dotted, value in NUMERICS_PROFILES["accuracy"].items():
        section, key = dotted.split(".")
        assert getattr(getattr(acc, section), key) == value
    info = derived_quantities(acc)
    assert info["sampling"]["focal_px_per_lambda_over_d"] >= 4.4
    spacing = NUMERICS_PROFILES["accuracy"]["wfs.modulation_spacing_lambda_over_d"]
    assert [b["modulation_points"] for b in info["bands"]] == [
        default_modulation_points(b["modulation_lambda_over_d"], spacing) for b in info["bands"]
    ]
    explicit = config_from_dict(
        {"wfs": {"pupil_edge": "binary"}, "numerics": {"profile": "accuracy"}}
    )
    assert explicit.wfs.pupil_edge == "binary" and explicit.wfs.focal_sampling == 4.4
    with pytest.raises(ConfigError) as err:
        config_from_dict({"numerics": {"profile": "acurate"}})
    assert err.value.key == "numerics.profile"


def test_options_reach_the_built_sensor():
    from soapy_pwfs.assembly import resolve
    from soapy_pwfs.assembly.build import build_optics, calibration_key

    from .helpers import small

    cfg = resolve(config_from_dict(small(wfs={"focal_sampling": 4.0, "pupil_edge": "grey"})))
    pupil, pyramid = build_optics(cfg)
    assert pyramid.geometry.focal_px_per_lambda_over_d >= 4.0
    assert 0 < pupil[pupil < 1].max() < 1  # grey edge pixels
    base = resolve(config_from_dict(small()))
    # the options are part of the calibration key
    assert calibration_key(cfg) != calibration_key(base)
