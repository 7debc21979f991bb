"""The polychromatic pyramid: shared modulation on sky, shared geometry, fused batches."""

from __future__ import annotations

import numpy as np
import pytest

from soapy_pwfs.errors import ParameterError
from soapy_pwfs.optics import PolychromaticPyramid, Pyramid, make_geometry
from soapy_pwfs.optics.fft import FFTBackend
from soapy_pwfs.optics.slopes import quadrant_images

D = 8.0


@pytest.fixture(scope="module")
def setup():
    geometry = make_geometry(20, 2, 4)
    backend = FFTBackend("double")
    return geometry, backend


def test_one_band_equals_the_monochromatic_pyramid(setup):
    geometry, backend = setup
    rng = np.random.default_rng(0)
    opd = 50.0 * rng.standard_normal((geometry.n_phase,) * 2)
    mono = Pyramid(1700.0, D, 0.08, geometry, central_obstruction=0.14, backend=backend)
    poly = PolychromaticPyramid(
        [1700.0], D, 0.08, geometry, central_obstruction=0.14, backend=backend
    )
    assert np.allclose(poly.intensity(opd)[0], mono.intensity(opd), rtol=1e-12, atol=1e-15)


def test_fused_bands_equal_separate_monochromatic_pyramids(setup):
    geometry, backend = setup
    rng = np.random.default_rng(1)
    opds = 50.0 * rng.standard_normal((3, geometry.n_phase, geometry.n_phase))
    waves = [500.0, 900.0, 1700.0]
    poly = PolychromaticPyramid(waves, D, 0.08, geometry, backend=backend)
    fused = poly.intensities(opds)
    for b, w in enumerate(waves):
        mono = Pyramid(w, D, 0.08, geometry, backend=backend)
        assert np.allclose(fused[:, b], mono.intensities(opds), rtol=1e-11, atol=1e-15)


def test_modulation_shared_on_sky_scales_as_inverse_wavelength(setup):
    geometry, backend = setup
    waves = np.array([500.0, 800.0, 1200.0, 1700.0])
    poly = PolychromaticPyramid(waves, D, 0.08, geometry, backend=backend)
    radius = poly.modulation_lambda_over_d
    assert np.allclose(radius * waves, radius[0] * waves[0], rtol=1e-12)
    # 0.08" on 8 m: 6.21 lambda/D at 500 nm and 1.83 at 1700 nm (computed, not copied).
    lam_d_arcsec = 500e-9 / D * 180 / np.pi * 3600
    assert radius[0] == pytest.approx(0.08 / lam_d_arcsec, rel=1e-12)
    assert radius[0] == pytest.approx(6.21, abs=0.01) and radius[-1] == pytest.approx(
        1.83, abs=0.01
    )
    # Points follow each band's circumference (<= 1 lambda/D apart).
    assert np.all(2 * np.pi * radius / poly.n_modulation_points <= 1.0 + 1e-12)


def _footprint_centroid(image, pupil_mask):
    """Centroid (y, x) of the pixels lit above half the median level in the pupil."""
    y, x = np.nonzero(image > 0.5 * np.median(image[pupil_mask]))
    return np.array([y.mean(), x.mean()]), len(y)


def test_pupil_images_of_all_bands_coincide():
    """Where a pupil image lands depends on the phase sampling and the mask slopes only.

    With a large modulation (little light diffracted by the pyramid edges) the lit
    footprints of a 500 and a 1700 nm band coincide within 0.01 px and sit on the
    geometric pupil. (At 0.08" the light *inside* the footprint is chromatic: edge
    diffraction scales with lambda/D; see docs/model_choices.md.)
    """
    from soapy_pwfs.optics.slopes import valid_pixel_map

    geometry = make_geometry(40, 2, 4)
    poly = PolychromaticPyramid([500.0, 1700.0], D, 0.4, geometry, central_obstruction=0.14)
    mask = valid_pixel_map(poly.pupil, geometry, threshold=1.0)
    geometric, _ = _footprint_centroid(mask.astype(float), mask)
    images = poly.intensity(np.zeros((geometry.n_phase,) * 2))
    for q500, q1700 in zip(
        quadrant_images(images[0], geometry), quadrant_images(images[1], geometry), strict=True
    ):
        c500, n500 = _footprint_centroid(q500, mask)
        c1700, n1700 = _footprint_centroid(q1700, mask)
        assert np.all(np.abs(c500 - c1700) < 0.01)
        assert abs(n500 - n1700) <= 0.02 * n500  # edge pixels only
        assert np.all(np.abs(c500 - geometric) < 0.05)


def test_bad_band_lists_are_refused(setup):
    geometry, backend = setup
    with pytest.raises(ParameterError) as err:
        PolychromaticPyramid([1700.0, 500.0], D, 0.08, geometry, backend=backend)
    assert err.value.parameter == "wavelengths_nm"
    with pytest.raises(ParameterError) as err:
        PolychromaticPyramid(
            [500.0, 1700.0], D, 0.08, geometry, n_modulation_points=[4], backend=backend
        )
    assert err.value.parameter == "n_modulation_points"
    # 0.5" is 9.7 lambda/D at 2000 nm but 38.8 lambda/D at 500 nm: beyond the 20 lambda/D
    # half-field of 40 phase px.
    with pytest.raises(ParameterError) as err:
        PolychromaticPyramid([500.0, 2000.0], D, 0.5, geometry, backend=backend)
    assert err.value.parameter == "modulation_arcsec" and "500 nm" in str(err.value)
