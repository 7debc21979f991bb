"""The broadband CCD: one polychromatic image, the spectrum-weighted sum of all samples."""

from __future__ import annotations

import numpy as np
import pytest

from soapy_pwfs.detectors.ccd import CCDDetector
from soapy_pwfs.optics import PolychromaticPyramid, Pyramid, make_geometry
from soapy_pwfs.optics.fft import FFTBackend
from soapy_pwfs.optics.spectral import SpectralSampling


def test_ccd_over_contiguous_bands_is_one_broadband_image():
    geometry = make_geometry(16, 2, 4)
    backend = FFTBackend("double")
    waves, widths = [585.0, 855.0, 1125.0], [270.0, 270.0, 270.0]
    sampling = SpectralSampling.from_bands(waves, widths, [3, 2, 2])
    # A falling photon spectrum across 450-1260 nm.
    sampling = sampling.with_weights(sampling.wavelengths_nm**-1.5)
    band_photons = np.array([3e4, 2e4, 1.5e4])
    pyr = PolychromaticPyramid(
        waves, 8.0, 0.08, geometry, backend=backend, spectral_sampling=sampling
    )
    opd = 40.0 * np.random.default_rng(1).standard_normal((geometry.n_phase,) * 2)
    channel_photons = band_photons[sampling.band_of_sample] * sampling.weights
    qe = [0.6, 0.8, 0.7]
    ccd = CCDDetector(
        (geometry.detector_size_px,) * 2, 1e-3, quantum_efficiency=qe,
        channel_band=sampling.band_of_sample,
    )  # fmt: skip
    image = ccd.expected_counts(pyr.channel_intensities(opd)[0] * channel_photons[:, None, None])
    expected = np.zeros_like(image[0])
    for w, b, n in zip(
        sampling.wavelengths_nm, sampling.band_of_sample, channel_photons, strict=True
    ):
        expected += qe[b] * n * Pyramid(w, 8.0, 0.08, geometry, backend=backend).intensity(opd)
    assert image.shape[0] == 1
    np.testing.assert_allclose(image[0], expected, rtol=1e-10, atol=1e-9)
    # The same as the band images (each its samples' weighted sum) summed by the CCD.
    bands = pyr.intensity(opd) * band_photons[:, None, None]
    band_ccd = CCDDetector((geometry.detector_size_px,) * 2, 1e-3, quantum_efficiency=qe)
    np.testing.assert_allclose(band_ccd.expected_counts(bands), image, rtol=1e-10)
    assert image.sum() == pytest.approx(float(np.dot(qe, band_photons)), rel=1e-6)


def test_channel_band_must_index_the_band_qe():
    with pytest.raises(ValueError, match="channel_band"):
        CCDDetector((4, 4), 1e-3, quantum_efficiency=[0.5, 0.6], channel_band=[0, 1, 2])
