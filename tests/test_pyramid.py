"""Physics of the monochromatic pyramid: symmetry, tilt response, conservation, models."""

from __future__ import annotations

import numpy as np
import pytest

from soapy_pwfs.errors import ParameterError
from soapy_pwfs.optics import Pyramid, SlopeComputer, circular_pupil, make_geometry
from soapy_pwfs.optics.fft import FFTBackend
from soapy_pwfs.optics.geometry import bin_image
from soapy_pwfs.optics.pyramid import default_modulation_points
from soapy_pwfs.optics.slopes import quadrant_images, valid_pixel_map

D = 8.0


def tilt_opd(amplitude_lambda_over_d: float, wavelength_nm: float, n: int, axis: int = 1):
    """OPD (nm) of a tilt moving the PSF by ``amplitude`` lambda/D along ``axis``."""
    x = (np.arange(n) + 0.5 - n / 2) / n  # pupil coordinate in units of D
    ramp = amplitude_lambda_over_d * wavelength_nm * x
    return np.broadcast_to(ramp[None, :] if axis == 1 else ramp[:, None], (n, n)).copy()


@pytest.fixture(scope="module")
def geometry():
    return make_geometry(24, 2, 4)


@pytest.fixture(scope="module")
def backend():
    return FFTBackend(precision="double")


@pytest.fixture(scope="module")
def pyr500(geometry, backend):
    # 0.08" at 500 nm on 8 m: 6.2 lambda/D, the paper's short band.
    return Pyramid(500.0, D, 0.08, geometry, backend=backend)


def slopes_for(pyr, opd):
    sc = SlopeComputer(pyr.geometry, valid_pixel_map(pyr.pupil, pyr.geometry))
    sc.set_reference(pyr.intensity(np.zeros_like(opd)))
    return sc(pyr.intensity(opd)), sc


def test_paper_geometry_sizes():
    g = make_geometry(40, 2, 4)
    assert (g.n_phase, g.fft_size, g.detector_size_px) == (80, 176, 88)
    assert g.focal_px_per_lambda_over_d == pytest.approx(2.2)
    assert g.field_of_view_lambda_over_d == 80
    # Pupils 4 px apart, 2 px from the frame edges (half a gap: equal spacing on the torus).
    assert (g.detector_start(-1), g.detector_start(+1)) == (2, 46)


def test_flat_wavefront_slope_maps_are_antisymmetric_with_zero_mean(pyr500):
    """A flat wavefront gives no net slope: each face's pupil image is the mirror of the
    opposite face's, so raw Sx is odd in x (and Sy odd in y) and averages to zero."""
    n = pyr500.geometry.n_phase
    image = pyr500.intensity(np.zeros((n, n)))
    sc = SlopeComputer(pyr500.geometry, valid_pixel_map(pyr500.pupil, pyr500.geometry))
    maps = sc.to_maps(sc.raw(image))
    sx, sy = np.nan_to_num(maps[0]), np.nan_to_num(maps[1])
    assert np.allclose(sx, -sx[:, ::-1], atol=1e-9)
    assert np.allclose(sy, -sy[::-1, :], atol=1e-9)
    half = sc.n_slopes // 2
    assert abs(sc.raw(image)[:half].mean()) < 1e-9
    sc.set_reference(image)
    assert np.allclose(sc(image), 0.0, atol=1e-12)


def test_small_tip_gives_positive_linear_sx_and_no_sy(pyr500):
    n = pyr500.geometry.n_phase
    s1, _ = slopes_for(pyr500, tilt_opd(0.05, 500.0, n))
    s2, _ = slopes_for(pyr500, tilt_opd(0.10, 500.0, n))
    half = len(s1) // 2
    assert s1[:half].mean() > 0
    assert s2[:half].mean() / s1[:half].mean() == pytest.approx(2.0, rel=0.01)
    # Sy averages to zero (it is odd in y by the mirror symmetry of an x tilt).
    assert abs(s1[half:].mean()) < 1e-6 * abs(s1[:half].mean()) + 1e-12
    # A tilt along y moves signal to Sy, not Sx.
    sy, _ = slopes_for(pyr500, tilt_opd(0.05, 500.0, n, axis=0))
    assert sy[half:].mean() == pytest.approx(s1[:half].mean(), rel=1e-6)
    assert abs(sy[:half].mean()) < 1e-9


def test_tilt_response_follows_geometric_law_of_modulated_pyramid(pyr500):
    """Geometric optics: a PSF circling at radius r around a tip tilted by a sees the +x
    faces a fraction 1/2 + asin(a/r)/pi of the time, so <Sx> = (2/pi) asin(a/r).
    Diffraction (finite lambda/D) keeps the simulated response within 6 % of it
    (3 % in the linear regime, up to 5 % at a = 0.8 r on this 48 px grid)."""
    n = pyr500.geometry.n_phase
    r = pyr500.modulation_lambda_over_d
    for a in (0.5, 1.0, 2.0, 3.0, 4.0, 5.0):
        s, _ = slopes_for(pyr500, tilt_opd(a, 500.0, n))
        geometric = 2 / np.pi * np.arcsin(a / r)
        assert s[: len(s) // 2].mean() == pytest.approx(geometric, rel=0.06, abs=0.003)


def test_beyond_modulation_the_response_saturates(geometry, backend):
    pyr = Pyramid(1700.0, D, 0.08, geometry, backend=backend)  # r = 1.83 lambda/D
    n = geometry.n_phase
    values = [slopes_for(pyr, tilt_opd(a, 1700.0, n))[0] for a in (3.0, 5.0)]
    means = [v[: len(v) // 2].mean() for v in values]
    assert means[0] > 0.9 and abs(means[1] - means[0]) < 0.1


def test_intensity_conserves_photons_and_binning_is_exact(pyr500):
    rng = np.random.default_rng(3)
    n = pyr500.geometry.n_phase
    opd = 80.0 * rng.standard_normal((n, n))
    image = pyr500.intensity(opd)
    assert image.sum() == pytest.approx(1.0, abs=1e-9)
    fine = pyr500.propagator.intensities(opd, binned=False)[0, 0]
    assert np.allclose(bin_image(fine, 2), image)
    assert bin_image(fine, 2).sum() == pytest.approx(fine.sum(), rel=1e-12)


def test_shifted_mask_agrees_with_direct_model_and_converges_with_focal_sampling(backend):
    """Both discretise the same continuous model; they differ by focal-plane sampling.
    The difference must fall as the FFT padding grows (2.2 -> 4.4 px per lambda/D)."""
    rng = np.random.default_rng(1)
    n_det = 16
    pupil = circular_pupil(2 * n_det)
    smooth = np.fft.ifft2(
        np.fft.fft2(rng.standard_normal((2 * n_det,) * 2))
        * (np.hypot(*np.meshgrid(np.fft.fftfreq(32), np.fft.fftfreq(32))) < 0.1)
    ).real
    opd = 60.0 * smooth / smooth.std()
    differences = []
    for side in (2 * (n_det + 4), 4 * (n_det + 4)):
        g = make_geometry(n_det, 2, 4, detector_size_px=side)
        fast = Pyramid(1700.0, D, 0.08, g, pupil=pupil, backend=backend)
        ref = Pyramid(1700.0, D, 0.08, g, pupil=pupil, backend=backend, method="direct")
        a, _ = slopes_for(fast, opd)
        b, _ = slopes_for(ref, opd)
        differences.append(np.linalg.norm(a - b) / np.linalg.norm(b))
    assert differences[0] < 0.08
    assert differences[1] < 0.5 * differences[0]


def test_separable_propagation_equals_two_dimensional_ffts(backend):
    """The row/column split with shared row stages is an exact rewrite, not a model."""
    from soapy_pwfs.optics import PolychromaticPyramid

    g = make_geometry(20, 2, 4)
    rng = np.random.default_rng(11)
    opds = 60.0 * rng.standard_normal((3, g.n_phase, g.n_phase))
    ref = PolychromaticPyramid(
        [500.0, 1700.0], D, 0.08, g, backend=backend, method="shifted_mask"
    ).intensities(opds)
    fast = PolychromaticPyramid(
        [500.0, 1700.0], D, 0.08, g, backend=backend, method="separable", chunk_bytes=2**18
    ).intensities(opds)
    assert np.allclose(fast, ref, rtol=1e-10, atol=1e-15)


def test_slopes_converge_with_modulation_points(geometry, backend):
    rng = np.random.default_rng(0)
    n = geometry.n_phase
    k = np.hypot(*np.meshgrid(np.fft.fftfreq(n), np.fft.fftfreq(n)))
    smooth = np.fft.ifft2(np.fft.fft2(rng.standard_normal((n, n))) * (k < 0.15)).real
    opd = 25.0 * smooth / smooth.std()
    r = Pyramid(500.0, D, 0.08, geometry, backend=backend).modulation_lambda_over_d
    default = default_modulation_points(r)
    assert default == 40
    errors = {}
    ref, _ = slopes_for(
        Pyramid(500.0, D, 0.08, geometry, n_modulation_points=4 * default, backend=backend), opd
    )
    for count in (default // 2, default, 2 * default):
        s, _ = slopes_for(
            Pyramid(500.0, D, 0.08, geometry, n_modulation_points=count, backend=backend), opd
        )
        errors[count] = np.linalg.norm(s - ref) / np.linalg.norm(ref)
    assert errors[default // 2] > errors[default] > errors[2 * default]
    assert errors[default] < 0.05


def test_single_and_double_precision_agree(geometry):
    rng = np.random.default_rng(5)
    n = geometry.n_phase
    opd = 40.0 * rng.standard_normal((n, n))
    single = Pyramid(1700.0, D, 0.08, geometry, backend=FFTBackend("single"))
    double = Pyramid(1700.0, D, 0.08, geometry, backend=FFTBackend("double"))
    a, _ = slopes_for(single, opd)
    b, _ = slopes_for(double, opd)
    assert np.linalg.norm(a - b) / np.linalg.norm(b) < 1e-4


def test_numba_and_numpy_kernels_agree(geometry, backend):
    rng = np.random.default_rng(6)
    n = geometry.n_phase
    opd = 40.0 * rng.standard_normal((2, n, n))
    fast = Pyramid(1700.0, D, 0.08, geometry, backend=backend, kernels="numba")
    slow = Pyramid(1700.0, D, 0.08, geometry, backend=backend, kernels="numpy")
    assert np.allclose(fast.intensities(opd), slow.intensities(opd), rtol=1e-10, atol=1e-14)


def test_batched_stack_equals_one_by_one(pyr500):
    rng = np.random.default_rng(7)
    n = pyr500.geometry.n_phase
    opds = 30.0 * rng.standard_normal((5, n, n))
    stacked = pyr500.intensities(opds)
    for i in range(5):
        assert np.allclose(stacked[i], pyr500.intensity(opds[i]), atol=1e-14)


def test_pupil_images_sit_where_the_geometry_says(pyr500):
    n = pyr500.geometry.n_phase
    quads = quadrant_images(pyr500.intensity(np.zeros((n, n))), pyr500.geometry)
    inside = quads.sum() / pyr500.intensity(np.zeros((n, n))).sum()
    assert inside > 0.9  # most light lands in the four pupil footprints
    assert np.allclose(quads.sum(axis=(1, 2)), quads.sum() / 4, rtol=1e-9)


def test_modulation_beyond_field_of_view_is_refused(geometry):
    with pytest.raises(ParameterError) as err:
        Pyramid(500.0, D, 2.0, geometry)
    assert err.value.parameter == "modulation_arcsec"
    assert "field of view" in str(err.value)


def test_inconsistent_sampling_is_refused():
    with pytest.raises(ParameterError) as err:
        make_geometry(40, 2, 3)
    assert err.value.parameter == "pupil_separation_px"
    with pytest.raises(ParameterError) as err:
        make_geometry(40, 0, 4)
    assert err.value.parameter == "oversampling"


def test_modulated_psf_is_a_ring_of_the_modulation_radius(pyr500):
    """The figure helper: the time-averaged PSF at the tip is a ring of radius r."""
    n = pyr500.geometry.n_phase
    psf = pyr500.focal_intensity(np.zeros((n, n)))
    assert psf.sum() == pytest.approx(1.0, rel=1e-9)
    size = psf.shape[0]
    y, x = np.indices(psf.shape) - size / 2 + 0.5  # apex between four samples
    radius = np.hypot(y, x) / pyr500.geometry.focal_px_per_lambda_over_d
    ring = psf[np.abs(radius - pyr500.modulation_lambda_over_d) < 1.0].sum()
    centre = psf[radius < 1.0].sum()
    assert ring > 0.5 and centre < 0.02
