"""Physics and statistics checks of the MKID detector model."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from soapy_pwfs.detectors.band_confusion import band_confusion_matrix, default_band_edges
from soapy_pwfs.detectors.dead_time import dead_time_loss
from soapy_pwfs.detectors.energy import HC_EV_NM, resolving_power_at
from soapy_pwfs.detectors.mkid import MKIDDetector
from soapy_pwfs.detectors.photon_list import frame_from_photon_list, non_paralyzable_keep

BANDS = [800.0, 1000.0, 1200.0, 1400.0]


def _flat_photons(det: MKIDDetector, level: float) -> np.ndarray:
    return np.full((det.n_output_bands, *det.shape), float(level))


# ------------------------------------------------------------------ energy resolution


def test_confusion_rows_sum_to_one():
    for scaling in ("constant_energy_width", "constant_R", "fano"):
        for r0 in (2.0, 10.0, 50.0):
            c = band_confusion_matrix(BANDS, None, r0, 1000.0, scaling)
            assert c.shape == (4, 4)
            assert np.all(c >= 0.0)
            np.testing.assert_allclose(c.sum(axis=1), 1.0, atol=1e-12)
    # Custom edges with open outer edges also cover every energy.
    c = band_confusion_matrix(BANDS, [0.0, 850.0, 1100.0, 1250.0, np.inf], 5.0)
    np.testing.assert_allclose(c.sum(axis=1), 1.0, atol=1e-12)


def test_finite_outer_edges_lose_photons():
    # A closed band range rejects measured energies outside it, so rows sum to < 1.
    c = band_confusion_matrix(BANDS, [700.0, 900.0, 1100.0, 1300.0, 1500.0], 5.0)
    sums = c.sum(axis=1)
    assert np.all(sums < 1.0)
    assert sums[0] < 0.99 and sums[-1] < 0.9


def test_infinite_resolution_is_identity():
    c = band_confusion_matrix(BANDS, None, math.inf)
    assert np.array_equal(c, np.eye(4))
    det = MKIDDetector((2, 2), BANDS, 1e-3)
    assert np.array_equal(det.confusion_matrix, np.eye(4))


def test_lower_resolution_leaks_more():
    rs = [40.0, 20.0, 10.0, 5.0, 2.0]
    mats = [band_confusion_matrix(BANDS, None, r) for r in rs]
    diag = np.array([np.diag(m) for m in mats])
    neighbour = np.array([m[1, 0] + m[1, 2] for m in mats])
    assert np.all(np.diff(diag, axis=0) < 0.0)
    assert np.all(np.diff(neighbour) > 0.0)
    # At R0 = 40 the bands are nearly separated; at R0 = 2 the middle band leaks most.
    assert diag[0].min() > 0.99
    assert diag[-1, 1] < 0.5


def test_confusion_matches_hand_gaussian():
    # Two bands, one edge at 1000 nm: leakage of the 800 nm band is the Gaussian tail
    # beyond E(1000 nm), with FWHM = E/R.
    r0, lam_ref = 10.0, 1000.0
    c = band_confusion_matrix([800.0, 1250.0], [0.0, 1000.0, np.inf], r0, lam_ref, "constant_R")
    e0, e_edge = HC_EV_NM / 800.0, HC_EV_NM / 1000.0
    sigma = e0 / r0 / (2.0 * math.sqrt(2.0 * math.log(2.0)))
    z = (e0 - e_edge) / sigma
    expected_leak = 0.5 * math.erfc(z / math.sqrt(2.0))
    assert c[0, 1] == pytest.approx(expected_leak, rel=1e-10)


def test_resolution_scalings():
    lam = np.array([500.0, 1000.0, 2000.0])
    r_cew = resolving_power_at(lam, 30.0, 1000.0, "constant_energy_width")
    np.testing.assert_allclose(r_cew, [60.0, 30.0, 15.0])
    # Constant energy width: R * lambda, i.e. the FWHM in energy E/R, is constant.
    fwhm_e = (HC_EV_NM / lam) / r_cew
    np.testing.assert_allclose(fwhm_e, fwhm_e[0], rtol=1e-12)
    np.testing.assert_allclose(resolving_power_at(lam, 30.0, 1000.0, "constant_R"), 30.0)
    np.testing.assert_allclose(
        resolving_power_at(lam, 30.0, 1000.0, "fano"), 30.0 * np.sqrt([2.0, 1.0, 0.5])
    )
    det = MKIDDetector((1, 1), BANDS, 1e-3, resolving_power=20.0, reference_wavelength_nm=1000.0)
    np.testing.assert_allclose(
        det.resolving_power_per_band * np.array(BANDS), 20.0 * 1000.0, rtol=1e-12
    )


def test_default_edges_are_midpoints():
    np.testing.assert_array_equal(default_band_edges(BANDS), [0.0, 900.0, 1100.0, 1300.0, np.inf])


# --------------------------------------------------------------------- frame model


def test_photon_conservation_ideal_detector():
    det = MKIDDetector((5, 6), BANDS, 1e-3, dead_time_us=0.0)
    rng = np.random.default_rng(1)
    photons = rng.uniform(0.0, 300.0, size=(4, 5, 6))
    np.testing.assert_allclose(det.expected_counts(photons), photons, rtol=1e-12, atol=0.0)


def test_confusion_conserves_photons_without_dead_time():
    det = MKIDDetector((3, 3), BANDS, 1e-3, resolving_power=8.0, dead_time_us=0.0)
    photons = np.random.default_rng(2).uniform(0.0, 100.0, size=(4, 3, 3))
    counts = det.expected_counts(photons)
    np.testing.assert_allclose(counts.sum(axis=0), photons.sum(axis=0), rtol=1e-12)
    # Red leakage into bluer bins and vice versa: band 0 input alone fills band 1 too.
    only_blue = np.zeros_like(photons)
    only_blue[0] = 100.0
    assert np.all(det.expected_counts(only_blue)[1] > 0.1)


def test_qe_per_band_applied():
    det = MKIDDetector(
        (2, 2), BANDS, 1e-3, dead_time_us=0.0, quantum_efficiency=[1.0, 0.5, 0.25, 0.0]
    )
    counts = det.expected_counts(_flat_photons(det, 40.0))
    np.testing.assert_allclose(counts[:, 0, 0], [40.0, 20.0, 10.0, 0.0])


def test_dead_time_loss_formula():
    tau = 10e-6
    n = np.array([0.0, 1e3, 5e4, 1e6])
    np.testing.assert_allclose(dead_time_loss(n, tau), n / (1.0 + n * tau))
    assert dead_time_loss(5e4, tau) == pytest.approx(5e4 / 1.5)
    # Saturates at 1/tau.
    assert dead_time_loss(1e12, tau) == pytest.approx(1e5, rel=1e-6)


def test_frame_dead_time_uses_pixel_total_rate():
    frame_time = 1e-3
    det = MKIDDetector((2, 2), BANDS, frame_time, dead_time_us=10.0, resolving_power=10.0)
    # 50 000 photons/s split over 4 bands: n tau = 0.5 in every pixel.
    photons = _flat_photons(det, 5e4 * frame_time / 4)
    counts = det.expected_counts(photons)
    np.testing.assert_allclose(counts.sum(axis=0), 5e4 * frame_time / 1.5, rtol=1e-12)
    # Every band of the pixel loses the same fraction.
    ideal = MKIDDetector((2, 2), BANDS, frame_time, dead_time_us=0.0, resolving_power=10.0)
    np.testing.assert_allclose(counts / ideal.expected_counts(photons), 1.0 / 1.5, rtol=1e-12)


def test_mean_of_frames_matches_expected_counts():
    det = MKIDDetector(
        (6, 6),
        BANDS,
        1e-3,
        resolving_power=15.0,
        dead_time_us=10.0,
        quantum_efficiency=[0.9, 0.8, 0.7, 0.6],
        dark_count_rate_hz=500.0,
        hot_pixel_fraction=0.2,
        pixel_yield=0.8,
        rng=np.random.default_rng(3),
    )
    photons = np.random.default_rng(4).uniform(0.0, 30.0, size=(4, 6, 6))
    expected = det.expected_counts(photons)
    rng = np.random.default_rng(5)
    n_frames = 2000
    frames = np.stack([det.detect(photons, rng) for _ in range(n_frames)])
    mean = frames.mean(axis=0)
    # Five standard errors of a Poisson mean per element (144 elements, fixed seed).
    tol = 5.0 * np.sqrt(expected / n_frames) + 1e-12
    assert np.all(np.abs(mean - expected) <= tol)


def test_poisson_variance_and_no_read_noise():
    det = MKIDDetector((4, 4), BANDS, 1e-3, resolving_power=20.0)
    photons = _flat_photons(det, 25.0)
    rng = np.random.default_rng(6)
    frames = np.stack([det.detect(photons, rng) for _ in range(3000)])
    assert np.array_equal(frames, np.round(frames))
    ratio = frames.var(axis=0, ddof=1).mean() / frames.mean(axis=0).mean()
    # Pooled over 64 elements x 3000 frames, the ratio's standard error is ~0.3 %.
    assert ratio == pytest.approx(1.0, abs=0.02)
    zero = det.detect(np.zeros_like(photons), rng)
    assert zero.dtype == np.float64
    assert np.array_equal(zero, np.zeros_like(photons))


def test_dead_pixels_yield_and_zero():
    det = MKIDDetector(
        (100, 100),
        BANDS,
        1e-3,
        pixel_yield=0.9,
        dark_count_rate_hz=1e3,
        hot_pixel_fraction=0.05,
        hot_pixel_rate_hz=1e4,
        rng=np.random.default_rng(7),
    )
    dead_fraction = 1.0 - det.alive_mask.mean()
    # Binomial standard error sqrt(0.09 / 1e4) = 0.003.
    assert dead_fraction == pytest.approx(0.1, abs=0.015)
    hot_among_alive = det.hot_mask[det.alive_mask].mean()
    assert hot_among_alive == pytest.approx(0.05, abs=0.012)
    assert not np.any(det.hot_mask & ~det.alive_mask)

    photons = _flat_photons(det, 10.0)
    dead = ~det.alive_mask
    assert np.all(det.expected_counts(photons)[:, dead] == 0.0)
    assert np.all(det.detect(photons, np.random.default_rng(8))[:, dead] == 0.0)
    plist = det.photon_list(photons, np.random.default_rng(9))
    assert not np.any(dead[plist["y"], plist["x"]])


def test_dark_and_hot_counts_shared_over_bands():
    frame_time = 2e-3
    det = MKIDDetector(
        (20, 20),
        BANDS,
        frame_time,
        dark_count_rate_hz=400.0,
        hot_pixel_fraction=0.3,
        hot_pixel_rate_hz=1e4,
        rng=np.random.default_rng(10),
    )
    counts = det.expected_counts(np.zeros((4, 20, 20)))
    cold = det.alive_mask & ~det.hot_mask
    np.testing.assert_allclose(counts[:, cold], 400.0 * frame_time / 4)
    np.testing.assert_allclose(counts[:, det.hot_mask], (400.0 + 1e4) * frame_time / 4)


def test_same_seed_same_frames():
    def make(seed: int) -> MKIDDetector:
        return MKIDDetector(
            (8, 8),
            BANDS,
            1e-3,
            resolving_power=10.0,
            pixel_yield=0.7,
            rng=np.random.default_rng(seed),
        )

    a, b, c = make(11), make(11), make(12)
    assert np.array_equal(a.alive_mask, b.alive_mask)
    assert not np.array_equal(a.alive_mask, c.alive_mask)
    photons = _flat_photons(a, 20.0)
    fa = a.detect(photons, np.random.default_rng(13))
    fb = b.detect(photons, np.random.default_rng(13))
    fc = a.detect(photons, np.random.default_rng(14))
    assert np.array_equal(fa, fb)
    assert not np.array_equal(fa, fc)
    la = a.photon_list(photons, np.random.default_rng(15))
    lb = b.photon_list(photons, np.random.default_rng(15))
    assert np.array_equal(la, lb)


# ------------------------------------------------------------------- photon stream


def test_dead_time_keep_matches_sequential_reference():
    rng = np.random.default_rng(16)
    tau, span = 1.0, 20.0
    pix = rng.integers(0, 7, size=400)
    t = rng.random(400) * span
    keep = non_paralyzable_keep(pix, t, tau, span)
    ref = np.zeros(400, dtype=bool)
    for p in range(7):
        idx = np.flatnonzero(pix == p)
        last = -np.inf
        for i in idx[np.argsort(t[idx])]:
            if t[i] - last >= tau:
                ref[i] = True
                last = t[i]
    assert np.array_equal(keep, ref)


def test_stream_dead_time_agrees_with_frame_model():
    frame_time, tau_us, rate = 0.1, 10.0, 5e4  # n tau = 0.5
    det = MKIDDetector((4, 5), [1000.0], frame_time, dead_time_us=tau_us)
    photons = np.full((1, 4, 5), rate * frame_time)
    plist = det.photon_list(photons, np.random.default_rng(17))
    frame_expected = det.expected_counts(photons).sum()
    assert frame_expected == pytest.approx(20 * dead_time_loss(rate, 1e-5) * frame_time)
    # Dead-time-limited counts are sub-Poisson, so the Poisson sigma is conservative.
    assert abs(plist.size - frame_expected) < 4.0 * math.sqrt(frame_expected)
    # Far from the no-dead-time count: the test can tell the two apart.
    assert plist.size < 0.75 * photons.sum()
    # No detected pair in a pixel closer than tau.
    for y in range(4):
        for x in range(5):
            ts = plist["time_s"][(plist["y"] == y) & (plist["x"] == x)]
            assert np.all(np.diff(ts) >= 1e-5 * (1 - 1e-9))


def test_stream_band_histogram_matches_confusion():
    det = MKIDDetector((1, 1), BANDS, 1.0, resolving_power=6.0, dead_time_us=0.0)
    photons = np.zeros((4, 1, 1))
    photons[1] = 2e5
    plist = det.photon_list(photons, np.random.default_rng(18))
    frac = np.bincount(plist["band"], minlength=4) / plist.size
    p = det.confusion_matrix[1]
    assert np.all(np.abs(frac - p) < 5.0 * np.sqrt(p * (1 - p) / plist.size) + 1e-12)
    # Measured wavelengths lie inside the bin they were assigned to; the true one is
    # the band's (monochromatic) centre.
    edges = det.band_edges_nm
    wl, b = plist["measured_wavelength_nm"], plist["band"]
    assert np.all((wl >= edges[b]) & (wl <= edges[b + 1]))
    assert np.all(plist["wavelength_nm"] == BANDS[1])


def test_stream_frame_roundtrip_mean():
    det = MKIDDetector(
        (3, 3),
        BANDS,
        1e-3,
        resolving_power=12.0,
        dead_time_us=10.0,
        dark_count_rate_hz=2e3,
        hot_pixel_fraction=0.3,
        pixel_yield=0.8,
        rng=np.random.default_rng(19),
    )
    photons = np.random.default_rng(20).uniform(0.0, 10.0, size=(4, 3, 3))
    rng = np.random.default_rng(21)
    n_frames = 1500
    total = np.zeros((4, 3, 3))
    for k in range(n_frames):
        plist = det.photon_list(photons, rng, t0_s=k * det.frame_time_s)
        assert np.all(np.diff(plist["time_s"]) >= 0.0)
        assert np.all((plist["time_s"] >= k * 1e-3) & (plist["time_s"] < (k + 1) * 1e-3))
        total += frame_from_photon_list(plist, det.shape, 4)
    mean = total / n_frames
    expected = det.expected_counts(photons)
    tol = 5.0 * np.sqrt(expected / n_frames) + 1e-12
    assert np.all(np.abs(mean - expected) <= tol)


def test_stream_is_fast():
    # 1e5 photons at ~1000 counts/s/pixel, so dead time removes only ~1 %.
    det = MKIDDetector((32, 32), BANDS, 0.1, resolving_power=20.0, dead_time_us=10.0)
    photons = _flat_photons(det, 1e5 / (4 * 32 * 32))
    t = time.perf_counter()
    plist = det.photon_list(photons, np.random.default_rng(22))
    elapsed = time.perf_counter() - t
    assert plist.size > 9.5e4
    assert elapsed < 1.0


# --------------------------------------------------------------------- validation


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"resolving_power": 0.0}, "resolving_power"),
        ({"resolving_power": -3.0}, "resolving_power"),
        ({"pixel_yield": 0.0}, "pixel_yield"),
        ({"pixel_yield": 1.5}, "pixel_yield"),
        ({"quantum_efficiency": 1.2}, "quantum_efficiency"),
        ({"quantum_efficiency": [1.0, 0.5, 1.01, 0.3]}, "quantum_efficiency"),
        ({"quantum_efficiency": [1.0, 0.5]}, "quantum_efficiency"),
        ({"band_wavelengths_nm": [1000.0, 800.0]}, "band_wavelengths_nm"),
        ({"band_wavelengths_nm": [800.0, 800.0]}, "band_wavelengths_nm"),
        ({"band_wavelengths_nm": [-5.0, 800.0]}, "band_wavelengths_nm"),
        ({"frame_time_s": 0.0}, "frame_time_s"),
        ({"dead_time_us": -1.0}, "dead_time_us"),
        ({"hot_pixel_fraction": 2.0}, "hot_pixel_fraction"),
        ({"dark_count_rate_hz": -1.0}, "dark_count_rate_hz"),
        ({"resolution_scaling": "linear"}, "resolution_scaling"),
        ({"band_edges_nm": [0.0, 1100.0, 900.0, 1300.0, np.inf]}, "band_edges_nm"),
        ({"band_edges_nm": [0.0, 850.0, 950.0, 1300.0, np.inf]}, "band_edges_nm"),
    ],
)
def test_bad_parameters_raise(kwargs, name):
    args = {"shape": (4, 4), "band_wavelengths_nm": BANDS, "frame_time_s": 1e-3}
    args.update(kwargs)
    with pytest.raises(ValueError, match=name):
        MKIDDetector(**args)


def test_bad_photons_and_rng():
    det = MKIDDetector((2, 2), BANDS, 1e-3)
    with pytest.raises(ValueError, match="photons"):
        det.expected_counts(np.ones((3, 2, 2)))
    with pytest.raises(ValueError, match="photons"):
        det.expected_counts(-np.ones((4, 2, 2)))
    with pytest.raises(TypeError, match="rng"):
        det.detect(np.ones((4, 2, 2)), 42)  # type: ignore[arg-type]
