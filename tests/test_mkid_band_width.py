"""Band confusion of MKID bands of finite width (photons spread across each band)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from soapy_pwfs.detectors.band_confusion import band_confusion_matrix, default_band_edges
from soapy_pwfs.detectors.energy import HC_EV_NM, resolving_power_at
from soapy_pwfs.detectors.mkid import MKIDDetector

FWHM_PER_SIGMA = 2.0 * math.sqrt(2.0 * math.log(2.0))
# Five contiguous 300 nm bins over 350-1850 nm (conf/mkid_5band.yaml).
CENTRES = np.array([500.0, 800.0, 1100.0, 1400.0, 1700.0])
SPACING = np.full(5, 300.0)
REPO = Path(__file__).resolve().parents[1]


def _monte_carlo_matrix(centres, widths, r0, n_per_band, rng, scaling="constant_energy_width"):
    """Independent draw: wavelengths uniform in each band, Gaussian energy error."""
    edges = default_band_edges(centres)
    counts = np.zeros((len(centres), len(centres)))
    for i, (c, w) in enumerate(zip(centres, widths, strict=True)):
        lam = c + w * (rng.random(n_per_band) - 0.5)
        energy = HC_EV_NM / lam
        sigma = energy / (resolving_power_at(lam, r0, 1000.0, scaling) * FWHM_PER_SIGMA)
        measured = energy + sigma * rng.standard_normal(n_per_band)
        with np.errstate(divide="ignore"):
            lam_meas = np.where(measured > 0.0, HC_EV_NM / np.maximum(measured, 0.0), np.inf)
        bins = np.clip(np.searchsorted(edges, lam_meas, side="right") - 1, 0, len(centres) - 1)
        counts[i] = np.bincount(bins, minlength=len(centres))
    return counts / n_per_band


def test_rows_sum_to_one_with_open_outer_edges():
    for scaling in ("constant_energy_width", "constant_R", "fano"):
        for r0 in (3.0, 30.0, 300.0):
            c = band_confusion_matrix(CENTRES, None, r0, 1000.0, scaling, SPACING)
            assert np.all(c >= 0.0)
            np.testing.assert_allclose(c.sum(axis=1), 1.0, atol=1e-12)
    # Bands wider than their bins (overlapping light) still keep every photon.
    c = band_confusion_matrix([800.0, 1000.0], None, 10.0, band_widths_nm=[500.0, 600.0])
    np.testing.assert_allclose(c.sum(axis=1), 1.0, atol=1e-12)


def test_zero_width_reproduces_centre_only_matrix():
    for r0 in (2.0, 10.0, 30.0):
        centre_only = band_confusion_matrix(CENTRES, None, r0)
        narrow = band_confusion_matrix(CENTRES, None, r0, band_widths_nm=1e-6 * CENTRES)
        np.testing.assert_allclose(narrow, centre_only, rtol=0.0, atol=1e-8)
    # The widths must matter: at R = 30 the centre-only matrix is the identity to
    # < 1e-4, the 300 nm bins leak percents.
    assert np.max(np.abs(band_confusion_matrix(CENTRES, None, 30.0) - np.eye(5))) < 1e-4
    assert band_confusion_matrix(CENTRES, None, 30.0, band_widths_nm=SPACING)[4, 3] > 0.04


def test_monte_carlo_matches_analytic_matrix():
    rng = np.random.default_rng(2024)
    n = 400_000
    for r0, scaling in ((30.0, "constant_energy_width"), (8.0, "constant_R")):
        analytic = band_confusion_matrix(CENTRES, None, r0, 1000.0, scaling, SPACING)
        drawn = _monte_carlo_matrix(CENTRES, SPACING, r0, n, rng, scaling)
        sigma = np.sqrt(analytic * (1.0 - analytic) / n)
        assert np.all(np.abs(drawn - analytic) <= 5.0 * sigma + 2.0 / n)
        # Sensitive: the centre-only matrix is far outside the statistical error.
        centre_only = band_confusion_matrix(CENTRES, None, r0, 1000.0, scaling)
        assert np.max(np.abs(drawn - centre_only) / (sigma + 1.0 / n)) > 20.0


def test_photon_list_draws_across_the_band():
    det = MKIDDetector(
        (1, 1), CENTRES, 1.0, resolving_power=30.0, band_widths_nm=SPACING, dead_time_us=0.0
    )
    photons = np.zeros((5, 1, 1))
    photons[3] = 3e5
    plist = det.photon_list(photons, np.random.default_rng(5))
    frac = np.bincount(plist["band"], minlength=5) / plist.size
    p = det.confusion_matrix[3]
    assert np.all(np.abs(frac - p) < 5.0 * np.sqrt(p * (1 - p) / plist.size) + 1e-12)
    assert frac[4] > 0.02  # the 1400 nm band leaks into the 1700 nm bin


def test_contiguous_bins_misassign_sigma_over_root_two_pi_width_per_edge():
    # A flat spectrum of density 1/w next to an edge loses the integral of the
    # Gaussian tail: sigma_lambda / (sqrt(2 pi) w) per edge, sigma_lambda the energy
    # sigma converted to wavelength at the edge.
    c = band_confusion_matrix(CENTRES, None, 30.0, band_widths_nm=SPACING)
    edges = default_band_edges(CENTRES)[1:-1]
    r_edge = resolving_power_at(edges, 30.0, 1000.0)
    sigma_lambda = edges / (r_edge * FWHM_PER_SIGMA)
    estimate = sigma_lambda / (math.sqrt(2.0 * math.pi) * SPACING[0])
    np.testing.assert_allclose(np.diag(c, 1), estimate, rtol=0.05)
    np.testing.assert_allclose(np.diag(c, -1), estimate, rtol=0.05)
    # Interior bands lose at both edges; the total misassignment is their sum.
    np.testing.assert_allclose(1.0 - np.diag(c)[1:-1], estimate[:-1] + estimate[1:], rtol=0.05)


def test_infinite_resolution_counts_the_band_fraction_in_each_bin():
    np.testing.assert_array_equal(
        band_confusion_matrix(CENTRES, None, math.inf, band_widths_nm=SPACING), np.eye(5)
    )
    # A 400 nm band at 800 nm with the bin edge at 900 nm: 1/4 of it is beyond.
    c = band_confusion_matrix([800.0, 1000.0], None, math.inf, band_widths_nm=[400.0, 100.0])
    np.testing.assert_allclose(c, [[0.75, 0.25], [0.0, 1.0]], atol=1e-12)


def test_bad_widths_are_refused():
    with pytest.raises(ValueError, match="one width per band"):
        band_confusion_matrix(CENTRES, None, 30.0, band_widths_nm=[100.0])
    with pytest.raises(ValueError, match="< 2 x the band centre"):
        band_confusion_matrix(CENTRES, None, 30.0, band_widths_nm=[1000.0, 1, 1, 1, 1])
    with pytest.raises(ValueError, match="band_widths_nm"):
        MKIDDetector((1, 1), CENTRES, 1e-3, band_widths_nm=[0.0] * 5)


def test_build_passes_the_configured_widths():
    from soapy_pwfs.assembly import load_plan
    from soapy_pwfs.assembly.build import build_detector

    plan = load_plan(REPO / "conf" / "mkid_5band.yaml")  # R = 30, 300 nm contiguous
    det = build_detector(plan, (4, 4))
    np.testing.assert_array_equal(det.band_widths_nm, SPACING)
    np.testing.assert_allclose(
        det.confusion_matrix,
        band_confusion_matrix(CENTRES, None, 30.0, 1000.0, "constant_energy_width", SPACING),
    )


def test_photon_list_unchanged_by_widths_that_stay_inside_their_bins():
    # R = inf and narrow bands: same events, same random stream, with or without widths.
    photons = np.random.default_rng(3).uniform(0.0, 50.0, size=(5, 2, 3))
    plain = MKIDDetector((2, 3), CENTRES, 1e-3, dead_time_us=0.0)
    wide = MKIDDetector((2, 3), CENTRES, 1e-3, dead_time_us=0.0, band_widths_nm=SPACING)
    a = plain.photon_list(photons, np.random.default_rng(4))
    b = wide.photon_list(photons, np.random.default_rng(4))
    assert a.tobytes() == b.tobytes()
    # A band reaching past its bin edge sends the overlapping fraction across.
    det = MKIDDetector(
        (1, 1), [800.0, 1000.0], 1.0, dead_time_us=0.0, band_widths_nm=[400.0, 100.0]
    )
    events = det.photon_list(np.array([2e5, 0.0]).reshape(2, 1, 1), np.random.default_rng(6))
    frac = np.mean(events["band"] == 1)
    assert abs(frac - 0.25) < 5.0 * math.sqrt(0.25 * 0.75 / events.size)
