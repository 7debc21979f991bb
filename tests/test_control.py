"""Interaction matrices of the schemes, SVD truncation, dead pixels."""

from __future__ import annotations

import numpy as np
import pytest

from soapy_pwfs.assembly import config_from_dict
from soapy_pwfs.assembly.build import build
from soapy_pwfs.control.reconstructor import svd_control_matrix
from soapy_pwfs.errors import ParameterError
from soapy_pwfs.families.pyramid import pyramid_sensor
from soapy_pwfs.families.schemes import make_scheme
from soapy_pwfs.optics.slopes import quadrant_images, valid_pixel_map
from tests.helpers import small

TWO_BANDS = {
    "wavelengths_nm": [700.0, 1700.0],
    "detector_pupil_px": 16,
    "oversampling": 2,
    "modulation_arcsec": 0.3,
}


@pytest.fixture(scope="module")
def two_band():
    cfg = config_from_dict(
        small(
            wfs=TWO_BANDS,
            dm={"n_modes": 20},
            control={"scheme": "combined"},
            photometry={"photons_per_frame": [2e5, 6e5]},
            numerics={"cache": False},
        )
    )
    return build(cfg)


def _sensor_for(components, scheme):
    n_bands = len(components.config.wfs.wavelengths_nm)
    return pyramid_sensor(
        components.optics,
        components.detector,
        components.photons_per_band,
        make_scheme(scheme, 0, n_bands),
    )


def test_combined_matrix_is_the_stack_of_band_matrices(two_band):
    c = two_band
    im = c.interaction
    bands = []
    for b in range(2):
        sensor = pyramid_sensor(
            c.optics, c.detector, c.photons_per_band, make_scheme("single", b, 2)
        )
        bands.append(sensor.interaction_matrix(c.dm.opd_nm, c.dm.n_modes, 10.0))
    assert np.allclose(im, np.vstack(bands), rtol=1e-6, atol=1e-9)


def test_summed_matrix_is_the_flux_weighted_sum_of_band_matrices(two_band):
    """Global normalisation: S_sum = sum_b F_b S_b / sum_b F_b, with F_b the mean
    four-pupil flux of band b over valid pixels; its push-pull derivative is the same
    flux-weighted sum of the band matrices (to first order in the push amplitude)."""
    c = two_band
    summed = _sensor_for(c, "summed").interaction_matrix(c.dm.opd_nm, c.dm.n_modes, 1.0)
    bands, flux = [], []
    for b in range(2):
        sensor = pyramid_sensor(
            c.optics, c.detector, c.photons_per_band, make_scheme("single", b, 2)
        )
        bands.append(sensor.interaction_matrix(c.dm.opd_nm, c.dm.n_modes, 1.0))
        quads = quadrant_images(sensor.reference_frames[b], c.optics.geometry)
        flux.append(quads.sum(axis=0)[sensor.signals.valid].mean())
    weights = np.array(flux) / np.sum(flux)
    expected = weights[0] * bands[0] + weights[1] * bands[1]
    assert np.linalg.norm(summed - expected) / np.linalg.norm(expected) < 2e-3
    # and it is not simply the unweighted mean
    plain = 0.5 * (bands[0] + bands[1])
    assert np.linalg.norm(summed - plain) / np.linalg.norm(expected) > 0.05


def test_truncating_smallest_singular_values_removes_tip_tilt(two_band):
    """The DESIGN pitfall: a modulated pyramid senses tip/tilt least, so zeroing the
    smallest singular values of a modal matrix takes tip/tilt (modes 0, 1) away."""
    im = two_band.interaction
    full = svd_control_matrix(im)
    assert full.n_removed == 0 and full.removed_modes == ()
    cut = svd_control_matrix(im, truncate_count=2)
    assert cut.n_removed == 2
    assert set(cut.removed_modes) == {0, 1}
    # the truncated reconstructor is (nearly) blind to a pure tip
    tip = np.zeros(im.shape[1])
    tip[0] = 1.0
    assert abs((cut.matrix @ (im @ tip))[0]) < 0.1
    assert (full.matrix @ (im @ tip))[0] == pytest.approx(1.0, rel=1e-6)


def test_relative_threshold_and_bad_truncation():
    rng = np.random.default_rng(0)
    im = rng.standard_normal((50, 10)) @ np.diag(np.logspace(0, -4, 10))
    cm = svd_control_matrix(im, rcond=1e-2)
    assert cm.n_removed == int(
        np.sum(
            np.linalg.svd(im, compute_uv=False)
            < 1e-2 * 1.0 * np.linalg.svd(im, compute_uv=False)[0]
        )
    )
    with pytest.raises(ParameterError):
        svd_control_matrix(im, truncate_count=10)


def test_dead_pixels_leave_the_valid_map_and_the_interaction_matrix():
    cfg = config_from_dict(
        small(
            detector={"pixel_yield": 0.9, "map_seed": 3},
            dm={"n_modes": 10},
            numerics={"cache": False},
        )
    )
    c = build(cfg)
    geometry = c.optics.geometry
    geometric = valid_pixel_map(c.pupil, geometry)
    alive = quadrant_images(c.detector.alive_mask, geometry).all(axis=0)
    assert np.array_equal(c.sensor.signals.valid, geometric & alive)
    assert c.sensor.signals.valid.sum() < geometric.sum()
    assert c.interaction.shape[0] == 2 * c.sensor.signals.valid.sum()
    # dead pixels record nothing, whatever the light
    frames, _ = c.sensor.measure(np.zeros((geometry.n_phase,) * 2), np.random.default_rng(0))
    assert np.all(frames[:, ~c.detector.alive_mask] == 0)


def test_noise_weighted_reconstructor_propagates_less_noise(two_band):
    """Gauss-Markov: with the slope noise covariance Cn, the weighted least-squares
    reconstructor has the smallest noise propagation trace(R Cn R^T) of all unbiased
    ones; the plain pseudo-inverse must not beat it."""
    c = two_band
    sensor = c.sensor
    variance = sensor.slope_noise_variance()
    # make the bands very unequal so weighting matters
    variance = variance * np.where(np.arange(len(variance)) < len(variance) // 2, 1.0, 30.0)
    plain = svd_control_matrix(c.interaction).matrix
    weighted = svd_control_matrix(c.interaction, row_weights=1 / np.sqrt(variance)).matrix
    noise = lambda r: float(np.sum(r**2 * variance[None, :]))  # noqa: E731
    assert noise(weighted) < 0.9 * noise(plain)
    # both are unbiased on the controlled space
    eye = np.eye(c.interaction.shape[1])
    assert np.allclose(weighted @ c.interaction, eye, atol=1e-6)
    assert np.allclose(plain @ c.interaction, eye, atol=1e-6)


def test_mmse_scheme_builds_and_shrinks_noisy_modes():
    cfg = config_from_dict(
        small(
            control={"scheme": "mmse"},
            dm={"n_modes": 15},
            photometry={"magnitude": 14.0},
            numerics={"cache": False},
        )
    )
    c = build(cfg)
    gain = np.diag(c.control.matrix @ c.interaction)
    # a minimum-variance reconstructor shrinks each mode's gain below 1 at low flux
    assert np.all(gain < 1.0) and np.all(gain > 0.0)


def test_channel_slices_cover_each_band_of_the_slope_vector(two_band):
    sensor = two_band.sensor
    n_valid = int(sensor.signals.valid.sum())
    assert sensor.n_slopes == two_band.interaction.shape[0] == 2 * 2 * n_valid
    assert sensor.channel_slices == [slice(0, 2 * n_valid), slice(2 * n_valid, 4 * n_valid)]


def _matrix_of_condition(rng, n_slopes: int, n_modes: int, kappa: float) -> np.ndarray:
    u, _ = np.linalg.qr(rng.normal(size=(n_slopes, n_modes)))
    v, _ = np.linalg.qr(rng.normal(size=(n_modes, n_modes)))
    s = np.geomspace(1.0, 1.0 / kappa, n_modes)
    return (u * s) @ v.T


def test_the_normal_equations_give_the_svds_control_matrix():
    """Plain, weighted, truncated (count and rcond) and chunked: the same matrix, the
    same singular values and the same removed modes as the SVD, for a condition number
    of 100 (relative difference ~ kappa^2 eps)."""
    from soapy_pwfs.control.reconstructor import normal_equations_control_matrix

    rng = np.random.default_rng(2)
    h = _matrix_of_condition(rng, 300, 40, 100.0)
    w = rng.uniform(0.5, 2.0, 300)
    for kwargs in ({}, {"row_weights": w}, {"truncate_count": 5}, {"rcond": 0.05}):
        exact = svd_control_matrix(h, **kwargs)
        fast = normal_equations_control_matrix(h, chunk_rows=64, **kwargs)
        scale = np.abs(exact.matrix).max()
        assert np.abs(fast.matrix - exact.matrix).max() / scale < 1e-10, kwargs
        np.testing.assert_allclose(fast.singular_values, exact.singular_values, rtol=1e-10)
        assert fast.n_removed == exact.n_removed and fast.removed_modes == exact.removed_modes
    one_block = normal_equations_control_matrix(h, chunk_rows=10**6).matrix
    np.testing.assert_allclose(one_block, normal_equations_control_matrix(h, chunk_rows=7).matrix,
                               rtol=0, atol=1e-12 * np.abs(one_block).max())  # fmt: skip


def test_the_normal_equations_lose_precision_as_the_condition_number_squared():
    """The documented limit: the error against the SVD grows as kappa^2 (1e2 -> 1e4:
    about 1e4 times larger) and stays below 100 kappa^2 eps."""
    from soapy_pwfs.control.reconstructor import normal_equations_control_matrix

    rng = np.random.default_rng(4)
    errors = {}
    for kappa in (1e2, 1e4):
        h = _matrix_of_condition(rng, 200, 30, kappa)
        exact = svd_control_matrix(h).matrix
        fast = normal_equations_control_matrix(h).matrix
        errors[kappa] = np.abs(fast - exact).max() / np.abs(exact).max()
        assert errors[kappa] < 100 * kappa**2 * np.finfo(float).eps
    assert errors[1e4] > 100 * errors[1e2]


def test_control_inverse_normal_equations_closes_the_same_loop():
    """``control.inverse: normal_equations`` in a closed loop: the Strehl of the SVD's to
    1e-9 (the same control matrix to ~1e-13, the same noise draws)."""
    from soapy_pwfs.assembly import config_from_dict
    from soapy_pwfs.loop import Simulation
    from tests.helpers import small

    def run(inverse):
        cfg = small(
            control={"inverse": inverse},
            loop={"frames": 40, "burn_in_frames": 10},
            numerics={"fft_planner": "estimate", "cache": False},
        )
        return Simulation(config_from_dict(cfg)).run().strehl

    np.testing.assert_allclose(run("normal_equations"), run("svd"), rtol=0, atol=1e-9)
