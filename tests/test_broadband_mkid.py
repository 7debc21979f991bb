"""Measured photon energies of the broadband MKID: true and measured wavelengths, confusion."""

from __future__ import annotations

import itertools
import math
from pathlib import Path

import numpy as np
import pytest

from soapy_pwfs.config.loader import load_config
from soapy_pwfs.detectors.band_confusion import band_confusion_matrix
from soapy_pwfs.detectors.energy import (
    SpectralChannels,
    band_confusion,
    broadband_bin_edges,
    channel_confusion_matrix,
    resolving_power_at,
)
from soapy_pwfs.detectors.mkid import MKIDDetector
from tests.helpers import spectral_channels_for

ROOT = Path(__file__).resolve().parents[1]
FWHM_PER_SIGMA = 2.0 * math.sqrt(2.0 * math.log(2.0))


def _contiguous_channels(edges_nm, samples_per_band):
    """Flat-spectrum channels: each band cut into equal sub-intervals."""
    lower, upper, band = [], [], []
    for b, (lo, hi) in enumerate(itertools.pairwise(edges_nm)):
        cuts = np.linspace(lo, hi, samples_per_band + 1)
        lower += list(cuts[:-1])
        upper += list(cuts[1:])
        band += [b] * samples_per_band
    return SpectralChannels.flat(lower, upper, band)


@pytest.mark.parametrize("resolving_power", [5.0, 10.0, 30.0])
@pytest.mark.parametrize("scaling", ["constant_R", "constant_energy_width"])
def test_measured_wavelength_scatter_matches_the_resolving_power(resolving_power, scaling):
    edges = [500.0, 800.0, 1100.0, 1400.0]
    channels = _contiguous_channels(edges, 3)
    det = MKIDDetector(
        (2, 2), [650.0, 950.0, 1250.0], 1.0, resolving_power=resolving_power,
        resolution_scaling=scaling, channels=channels,
    )  # fmt: skip
    photons = np.full((channels.n_channels, 2, 2), 2e4)
    plist = det.photon_list(photons, np.random.default_rng(4))
    true, measured = plist["wavelength_nm"], plist["measured_wavelength_nm"]
    # True wavelengths come from the sub-intervals, not from the band centres.
    assert np.unique(true).size > 0.9 * true.size
    assert true.min() >= 500.0 and true.max() <= 1400.0
    r = resolving_power_at(true, resolving_power, 1000.0, scaling)
    # FWHM = lambda / R, Gaussian in energy: sigma(lambda_m / lambda - 1) ~ 1 / (2.355 R)
    # (to first order; the 10 % tolerance of the requirement covers the second order
    # at R = 5).
    normalised = (measured / true - 1.0) * r * FWHM_PER_SIGMA
    assert np.std(normalised) == pytest.approx(1.0, rel=0.10)
    # ... and to 1 % in energy, where the model is exactly Gaussian.
    energy_error = (true / measured - 1.0) * r * FWHM_PER_SIGMA
    assert np.std(energy_error) == pytest.approx(1.0, rel=0.01)
    assert abs(np.mean(energy_error)) < 0.02


def test_photons_are_binned_by_their_measured_wavelength():
    edges = [500.0, 800.0, 1100.0]
    channels = _contiguous_channels(edges, 2)
    det = MKIDDetector((1, 1), [650.0, 950.0], 1.0, resolving_power=8.0, channels=channels)
    np.testing.assert_array_equal(det.band_edges_nm, [0.0, 800.0, np.inf])
    plist = det.photon_list(np.full((4, 1, 1), 5e4), np.random.default_rng(5))
    measured, band = plist["measured_wavelength_nm"], plist["band"]
    assert np.all((band == 0) == (measured < 800.0))


def test_band_confusion_is_the_identity_at_infinite_resolution():
    config = load_config(ROOT / "conf" / "mkid_broadband.yaml")
    channels = spectral_channels_for(config)
    edges = broadband_bin_edges(*channels.band_ranges_nm())
    np.testing.assert_array_equal(band_confusion(channels, edges, math.inf), np.eye(5))
    det = MKIDDetector((2, 2), config.wfs.wavelengths_nm, 1e-3, channels=channels)
    np.testing.assert_array_equal(det.band_confusion, np.eye(5))


def test_band_confusion_mixes_neighbouring_bins_at_low_resolution():
    config = load_config(ROOT / "conf" / "mkid_broadband.yaml", {"detector.resolving_power": 5.0})
    channels = spectral_channels_for(config)
    edges = broadband_bin_edges(*channels.band_ranges_nm())
    det = config.detector
    matrix = band_confusion(
        channels, edges, det.resolving_power, det.reference_wavelength_nm, det.resolution_scaling
    )
    np.testing.assert_allclose(matrix.sum(axis=1), 1.0, atol=1e-9)  # open outer bins
    for i in range(4):
        # Every pair of neighbouring bins exchanges more than 5 % of its photons.
        assert matrix[i, i + 1] + matrix[i + 1, i] > 0.05
    assert matrix[3, 2] > 0.05 and matrix[3, 4] > 0.05
    # Confusion grows to the red (R ~ 1 / lambda at constant energy width).
    off = 1.0 - np.diag(matrix)
    assert off[-2] > off[1] > off[0]
    # The same at R = 30 is far smaller.
    sharp = band_confusion(channels, edges, 30.0, det.reference_wavelength_nm)
    assert np.all(1.0 - np.diag(sharp) < 0.5 * off)


def test_band_confusion_follows_the_spectrum_inside_the_band():
    # Two contiguous bands; the same bins, a spectrum rising or falling to the edge
    # between them: more (fewer) photons near the edge, more (less) confusion.
    edges = broadband_bin_edges([600.0, 900.0], [900.0, 1200.0])

    def channels(slope):
        cuts = np.linspace(600.0, 1200.0, 13)
        mid = 0.5 * (cuts[1:] + cuts[:-1])
        weights = np.clip(1.0 + slope * (mid - 900.0) / 300.0 * np.where(mid < 900, 1, -1), 0, None)
        band = (mid > 900).astype(int)
        return SpectralChannels.flat(cuts[:-1], cuts[1:], band, weights)

    peaked = band_confusion(channels(0.9), edges, 10.0)
    flat = band_confusion(channels(0.0), edges, 10.0)
    dipped = band_confusion(channels(-0.9), edges, 10.0)
    assert peaked[0, 1] > flat[0, 1] > dipped[0, 1]


def test_flat_channels_reproduce_the_band_width_model():
    # One flat channel per band is the existing in-band model of band_confusion_matrix.
    centres, widths = np.array([500.0, 800.0, 1100.0]), np.array([300.0, 300.0, 300.0])
    edges = broadband_bin_edges(centres - widths / 2, centres + widths / 2)
    channels = SpectralChannels.flat(centres - widths / 2, centres + widths / 2, [0, 1, 2])
    for r in (5.0, 30.0):
        legacy = band_confusion_matrix(centres, edges, r, band_widths_nm=widths)
        np.testing.assert_allclose(channel_confusion_matrix(channels, edges, r), legacy, atol=2e-7)


def test_frame_model_uses_the_same_confusion_as_the_photon_list():
    edges = [500.0, 800.0, 1100.0, 1400.0]
    channels = _contiguous_channels(edges, 2)
    det = MKIDDetector((1, 1), [650.0, 950.0, 1250.0], 1.0, resolving_power=6.0, channels=channels)
    photons = np.zeros((6, 1, 1))
    photons[3] = 3e5  # the red half of the middle band only
    expected = det.expected_counts(photons)[:, 0, 0]
    np.testing.assert_allclose(expected, 3e5 * det.confusion_matrix[3], rtol=1e-12)
    plist = det.photon_list(photons, np.random.default_rng(6))
    counts = np.bincount(plist["band"], minlength=3)
    sigma = np.sqrt(expected)
    assert np.all(np.abs(counts - expected) < 5 * sigma + 1)
    # The red half leaks to the red neighbour more than to the blue one.
    assert expected[2] > 3 * expected[0]


def test_channels_take_their_band_qe():
    channels = _contiguous_channels([500.0, 800.0, 1100.0], 2)
    det = MKIDDetector(
        (1, 1), [650.0, 950.0], 1.0, channels=channels, quantum_efficiency=[0.5, 0.8]
    )
    counts = det.expected_counts(np.ones((4, 1, 1)))[:, 0, 0]
    np.testing.assert_allclose(counts, [1.0, 1.6])
