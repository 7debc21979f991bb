"""The broadband pyramid: wavelength samples through the one shared propagator."""

from __future__ import annotations

import numpy as np
import pytest

from soapy_pwfs.errors import ParameterError
from soapy_pwfs.optics import PolychromaticPyramid, Pyramid, make_geometry
from soapy_pwfs.optics.bands import default_modulation_points, modulation_radius_lambda_over_d
from soapy_pwfs.optics.fft import FFTBackend
from soapy_pwfs.optics.slopes import SlopeComputer, valid_pixel_map
from soapy_pwfs.optics.spectral import (
    DEFAULT_SAMPLE_FRACTIONAL_WIDTH,
    SpectralSampling,
    default_sample_count,
    sample_nodes,
)
from soapy_pwfs.optics.submodulation import (
    SubModulatedPyramid,
    modulation_slices,
)

D = 8.0


@pytest.fixture(scope="module")
def geometry():
    return make_geometry(16, 2, 4)


@pytest.fixture(scope="module")
def backend():
    return FFTBackend("double")


def _opd(geometry, seed=0, rms=60.0):
    rng = np.random.default_rng(seed)
    n = geometry.n_phase
    # A smooth screen: a few low-order Fourier components.
    y, x = np.mgrid[0:n, 0:n] / n
    opd = np.zeros((n, n))
    for _ in range(6):
        fx, fy = rng.integers(1, 4, size=2)
        opd += rng.standard_normal() * np.cos(2 * np.pi * (fx * x + fy * y) + rng.random() * 6)
    return rms * opd / opd.std()


def test_one_sample_per_band_is_the_band_model_bit_for_bit(geometry):
    # Single precision and the default separable method: what the loop runs.
    opd = np.stack([_opd(geometry, s) for s in range(3)])
    waves, widths = [500.0, 1700.0], [50.0, 170.0]
    plain = PolychromaticPyramid(waves, D, 0.08, geometry, central_obstruction=0.14)
    sampled = PolychromaticPyramid(
        waves,
        D,
        0.08,
        geometry,
        central_obstruction=0.14,
        spectral_sampling=SpectralSampling.from_bands(waves, widths, 1),
    )
    assert sampled.spectral_sampling is None  # one sample per band is the band model
    np.testing.assert_array_equal(sampled.intensities(opd), plain.intensities(opd))
    np.testing.assert_array_equal(sampled.channel_intensities(opd), plain.intensities(opd))
    np.testing.assert_array_equal(sampled.intensity(opd[0]), plain.intensity(opd[0]))


def test_broadband_image_is_the_weighted_sum_of_monochromatic_images(geometry, backend):
    waves, widths = [800.0, 1500.0], [400.0, 600.0]
    sampling = SpectralSampling.from_bands(waves, widths, [3, 4])
    # A sloped spectrum: the weights are not the flat fractions.
    weights = sampling.wavelengths_nm**-2.0
    sampling = sampling.with_weights(weights)
    pyr = PolychromaticPyramid(
        waves, D, 0.08, geometry, backend=backend, spectral_sampling=sampling
    )
    opd = _opd(geometry, 3)
    broadband = pyr.intensity(opd)
    for b in range(2):
        expected = np.zeros_like(broadband[b])
        members = np.flatnonzero(sampling.band_of_sample == b)
        shares = weights[members] / weights[members].sum()
        for s, share in zip(members, shares, strict=True):
            mono = Pyramid(sampling.wavelengths_nm[s], D, 0.08, geometry, backend=backend)
            expected += share * mono.intensity(opd)
        np.testing.assert_allclose(broadband[b], expected, rtol=1e-10, atol=1e-14)
        assert broadband[b].sum() == pytest.approx(1.0, rel=1e-9)


def test_each_sample_has_its_own_modulation_and_points(geometry, backend):
    sampling = SpectralSampling.from_bands([1000.0], [600.0], 5)
    pyr = PolychromaticPyramid(
        [1000.0], D, 0.16, geometry, backend=backend, spectral_sampling=sampling
    )
    radius = pyr.modulation_lambda_over_d
    for w, r, p in zip(sampling.wavelengths_nm, radius, pyr.n_modulation_points, strict=True):
        assert r == pytest.approx(modulation_radius_lambda_over_d(0.16, w, D), rel=1e-12)
        assert p == default_modulation_points(r)
    assert np.all(np.diff(radius) < 0)  # bluer samples: larger radius in lambda/D
    # Points given per band apply to every sample of the band.
    fixed = PolychromaticPyramid(
        [1000.0], D, 0.16, geometry, backend=backend, n_modulation_points=[24],
        spectral_sampling=sampling,
    )  # fmt: skip
    assert np.all(fixed.n_modulation_points == 24)
    # Dispersion offsets: one per sample.
    with pytest.raises(ParameterError, match="pupil_offset_px"):
        PolychromaticPyramid(
            [1000.0], D, 0.16, geometry, backend=backend, pupil_offset_px=[0.1],
            spectral_sampling=sampling,
        )  # fmt: skip
    shifted = PolychromaticPyramid(
        [1000.0], D, 0.16, geometry, backend=backend, pupil_offset_px=np.linspace(-0.2, 0.2, 5),
        spectral_sampling=sampling,
    )  # fmt: skip
    assert shifted.channel_intensities(np.zeros((geometry.n_phase,) * 2)).shape[1] == 5


@pytest.mark.parametrize(
    ("method", "kernels"),
    [
        ("separable", "numba"),
        ("separable", "numpy"),
        ("shifted_mask", "numba"),
        ("direct", "numpy"),
    ],
)
def test_point_images_average_to_the_cycle_image(geometry, backend, method, kernels):
    sampling = SpectralSampling.from_bands([600.0, 1400.0], [200.0, 400.0], 2)
    pyr = PolychromaticPyramid(
        [600.0, 1400.0], D, 0.12, geometry, backend=backend, method=method, kernels=kernels,
        spectral_sampling=sampling,
    )  # fmt: skip
    opd = np.stack([_opd(geometry, 5), _opd(geometry, 6)])
    points = pyr.point_intensities(opd)
    channels = pyr.channel_intensities(opd)
    band_of_point = pyr.propagator.band_of_point
    assert points.shape[1] == pyr.n_modulation_points.sum()
    for c in range(pyr.n_channels):
        mean = points[:, band_of_point == c].mean(axis=1)
        np.testing.assert_allclose(mean, channels[:, c], rtol=1e-9, atol=1e-14)
    # One point's image is the light of the PSF at that point: it sums to 1, but its
    # four pupils are not equally lit (the modulation averages that out).
    np.testing.assert_allclose(points.sum(axis=(-2, -1)), 1.0, rtol=1e-9)


def test_modulation_slices_give_each_point_its_share_of_the_cycle():
    counts = np.array([40, 12, 16])
    slice_points, fraction = modulation_slices(counts)
    assert fraction.sum() == pytest.approx(1.0, abs=1e-15)
    first = np.concatenate(([0], np.cumsum(counts)[:-1]))
    for c, (p, f0) in enumerate(zip(counts, first, strict=True)):
        share = np.bincount(slice_points[:, c] - f0, weights=fraction, minlength=p)
        np.testing.assert_allclose(share, 1.0 / p, rtol=1e-12)
        # Points follow each other around the circle in order.
        assert np.all(np.diff(slice_points[:, c]) >= 0)


def test_submodulated_sampled_pyramid_averages_to_the_channels(geometry, backend):
    sampling = SpectralSampling.from_bands([1200.0], [400.0], 3)
    pyr = PolychromaticPyramid(
        [1200.0], D, 0.16, geometry, backend=backend, spectral_sampling=sampling
    )
    sub = SubModulatedPyramid(pyr, 4)
    opd = _opd(geometry, 7)
    mean = np.mean([sub.intensity(opd, s) for s in range(4)], axis=0)
    np.testing.assert_allclose(mean, pyr.channel_intensities(opd)[0], rtol=1e-10, atol=1e-15)


def test_sample_placement_rules():
    waves, edges, fractions = sample_nodes(400.0, 700.0, 3, "midpoint")
    np.testing.assert_allclose(edges, [400.0, 500.0, 600.0, 700.0])
    np.testing.assert_allclose(waves, [450.0, 550.0, 650.0])
    np.testing.assert_allclose(fractions, 1 / 3)
    waves, edges, fractions = sample_nodes(400.0, 700.0, 5, "gauss_legendre")
    assert np.all((waves > edges[:-1]) & (waves < edges[1:]))  # each node in its interval
    assert fractions.sum() == pytest.approx(1.0)
    # A polynomial spectrum of degree 2K - 1 is integrated exactly by K GL nodes.
    assert np.sum(fractions * waves**9) * 300.0 == pytest.approx((700.0**10 - 400.0**10) / 10)
    # The default count keeps every sub-interval below 20 % of the band's blue edge.
    x = DEFAULT_SAMPLE_FRACTIONAL_WIDTH
    for centre, width in ((500.0, 50.0), (500.0, 300.0), (1700.0, 1020.0)):
        k = default_sample_count(centre, width)
        assert width / k / (centre - width / 2) <= x + 1e-12
        assert k == 1 or width / (k - 1) / (centre - width / 2) > x
    assert [default_sample_count(c, 270.0) for c in (585, 855, 1125, 1395, 1665)] == [
        3,
        2,
        2,
        2,
        1,
    ]  # conf/mkid_broadband.yaml


def test_slopes_converge_in_the_number_of_samples(geometry):
    # A 60 % band at 1200 nm: the distance from a converged reference falls with K
    # (midpoint rule: about as 1 / K^2 until the modulation-point steps of the
    # samples are reached; docs/broadband.md).
    valid = valid_pixel_map(np.ones((geometry.n_phase,) * 2), geometry, 0.5)
    slopes = SlopeComputer(geometry, valid)
    opd = _opd(geometry, 9, rms=150.0)

    def measure(k: int) -> np.ndarray:
        sampling = SpectralSampling.from_bands([1200.0], [720.0], k)
        pyr = PolychromaticPyramid([1200.0], D, 0.16, geometry, spectral_sampling=sampling)
        slopes.set_reference(pyr.intensity(np.zeros_like(opd)))
        return slopes(pyr.intensity(opd))[0]

    reference = measure(33)
    error = {
        k: np.linalg.norm(measure(k) - reference) / np.linalg.norm(reference) for k in (1, 3, 9)
    }
    assert error[1] > 0.01  # one sample at the centre is not the broadband sensor
    assert error[3] < error[1] / 3
    assert error[9] < error[3]
