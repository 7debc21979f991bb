"""Real detectors: EMCCD, e-APD, CMOS and the MKID's readout limit against closed forms.

Each noise model is checked against its closed form (the register's excess noise, the
coincidence loss of photon counting, a log-normal read-noise map's median and rms, the
mean a per-frame count cap keeps) and by Monte Carlo of its own draw.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats

from soapy_pwfs.assembly.build import build_detector, build_optics, build_sensor
from soapy_pwfs.assembly.plan import plan_from_dict
from soapy_pwfs.config.presets import preset_names, read_preset
from soapy_pwfs.detectors.count_rate import CountRateLimit, capped_poisson_mean
from soapy_pwfs.detectors.em_register import em_excess_noise_factor, multiply, simulate_register
from soapy_pwfs.detectors.integrating import IntegratingArray, photon_counting_probability
from soapy_pwfs.detectors.mkid import MKIDDetector
from soapy_pwfs.detectors.qe_curve import QECurve, band_quantum_efficiency
from soapy_pwfs.detectors.read_noise import lognormal_read_noise_map
from soapy_pwfs.errors import ConfigError
from tests.helpers import small

# ----------------------------------------------------------------------------- EM register


@pytest.mark.parametrize("gain,stages", [(1.0, 10), (10.0, 50), (600.0, 604), (5000.0, 604)])
def test_register_excess_noise_is_basden_closed_form(gain, stages):
    basden = 2.0 * (gain - 1.0) * gain ** (-(stages + 1.0) / stages) + 1.0 / gain
    assert em_excess_noise_factor(gain, stages) == pytest.approx(basden, rel=1e-12)


def test_register_excess_noise_tends_to_two_at_high_gain():
    assert em_excess_noise_factor(1e4, 10_000) == pytest.approx(2.0, abs=2e-3)
    assert em_excess_noise_factor(1.0, 604) == pytest.approx(1.0)


def test_register_stage_by_stage_has_the_stated_mean_and_excess_noise():
    """The branching register run stage by stage: output mean = G x input mean and, for
    Poisson input, output variance / mean = F^2 G (-> 2 G at high gain)."""
    rng = np.random.default_rng(3)
    gain, stages, mean_in = 100.0, 20, 4.0
    electrons = rng.poisson(mean_in, size=40_000)
    out = simulate_register(electrons, gain, stages, rng)
    assert out.mean() == pytest.approx(gain * mean_in, rel=0.015)
    f2 = em_excess_noise_factor(gain, stages)
    assert out.var() / out.mean() == pytest.approx(f2 * gain, rel=0.03)


def test_gamma_multiplication_has_the_register_statistics():
    rng = np.random.default_rng(4)
    electrons = rng.poisson(3.0, size=200_000)
    out = multiply(electrons, 2.0, rng)
    assert out.mean() == pytest.approx(3.0, rel=0.01)
    assert out.var() / out.mean() == pytest.approx(2.0, rel=0.02)
    assert np.all(out[electrons == 0] == 0.0)


# ----------------------------------------------------------------------------- EMCCD / e-APD


def _flat(mean_photons: float, shape=(60, 60)) -> np.ndarray:
    return np.full((1, *shape), mean_photons)


def test_emccd_analogue_mean_and_variance_follow_the_closed_form():
    gain, sigma_out, cic, dark = 600.0, 60.0, 0.01, 2.0
    f2 = em_excess_noise_factor(gain, 604)
    det = IntegratingArray(
        (60, 60),
        1e-3,
        quantum_efficiency=0.8,
        gain=gain,
        excess_noise_factor=f2,
        read_noise_e=sigma_out,
        spurious_charge_e=cic,
        dark_current_e_s=dark,
    )
    photons = _flat(2.0)
    charge = 0.8 * 2.0 + cic + dark * 1e-3
    assert det.mean_electrons(photons)[0, 0] == pytest.approx(charge)
    mean = det.expected_counts(photons)  # the background's mean subtracted
    assert mean[0, 0, 0] == pytest.approx(0.8 * 2.0)
    rng = np.random.default_rng(5)
    frames = np.stack([det.detect(photons, rng) for _ in range(60)])
    assert frames.mean() == pytest.approx(mean[0, 0, 0], rel=0.01)
    expected_var = f2 * charge + (sigma_out / gain) ** 2
    assert det.count_variance(mean)[0, 0, 0] == pytest.approx(expected_var)
    assert frames.var() == pytest.approx(expected_var, rel=0.03)


def test_cic_and_dark_add_their_stated_means_and_their_noise_without_light():
    """Without light: the charge's mean is the stated CIC + (dark + background) t; the
    dark-subtracted frames average 0 with the multiplied shot noise of that charge."""
    det = IntegratingArray(
        (100, 100),
        2e-3,
        gain=500.0,
        excess_noise_factor=2.0,
        spurious_charge_e=0.02,
        dark_current_e_s=5.0,
        background_e_s=10.0,
    )
    dark = np.zeros((1, 100, 100))
    b = 0.02 + (5.0 + 10.0) * 2e-3
    assert det.mean_electrons(dark)[0, 0] == pytest.approx(b)
    assert det.expected_counts(dark)[0, 0, 0] == 0.0
    frames = np.stack([det.detect(dark, np.random.default_rng(s)) for s in range(30)])
    assert frames.mean() == pytest.approx(0.0, abs=4 * math.sqrt(2 * b / frames.size))
    assert frames.var() == pytest.approx(2.0 * b, rel=0.05)
    assert det.count_variance(np.zeros(1))[0] == pytest.approx(2.0 * b)


def test_photon_counting_without_read_noise_is_the_coincidence_loss():
    mu = np.array([0.0, 0.05, 0.3, 1.0, 3.0])
    p = photon_counting_probability(mu, 0.0, 2.0, 5.0)
    np.testing.assert_allclose(p, 1.0 - np.exp(-mu), rtol=1e-12)


def test_photon_counting_false_counts_and_threshold_loss():
    """No light: only read noise above 5 sigma counts. One electron: the gamma output
    exceeds t with probability exp(-t) (Erlang of order 1, F^2 = 2)."""
    p0 = photon_counting_probability(np.zeros(1), 0.5, 2.0, 5.0)[0]
    assert p0 == pytest.approx(0.5 * math.erfc(5 / math.sqrt(2)), rel=1e-9)
    mu = 1e-4  # almost never two electrons at once
    p = photon_counting_probability(np.array([mu]), 0.5, 2.0, 5.0)[0]
    assert (p - p0) / mu == pytest.approx(math.exp(-0.5), rel=1e-3)


def test_photon_counting_frames_match_their_mean_and_binomial_variance():
    det = IntegratingArray(
        (80, 80),
        1e-3,
        gain=1000.0,
        excess_noise_factor=2.0,
        read_noise_e=100.0,
        photon_counting=True,
        threshold_sigma=5.0,
    )
    photons = _flat(0.4, (80, 80))
    mean = det.expected_counts(photons)[0, 0, 0]
    assert mean < 1.0 - math.exp(-0.4)  # threshold loss on top of coincidence
    rng = np.random.default_rng(6)
    frames = np.stack([det.detect(photons, rng) for _ in range(40)])
    assert set(np.unique(frames)) <= {0.0, 1.0}
    assert frames.mean() == pytest.approx(mean, abs=4 * math.sqrt(mean * (1 - mean) / frames.size))
    assert det.count_variance(np.array([mean]))[0] == pytest.approx(mean * (1 - mean))


def test_eapd_excess_noise_and_background():
    f = 1.3
    det = IntegratingArray(
        (60, 60), 1e-3, gain=60.0, excess_noise_factor=f, read_noise_e=20.0, background_e_s=100.0
    )
    photons = _flat(5.0)
    assert det.expected_counts(photons)[0, 0, 0] == pytest.approx(5.0)
    rng = np.random.default_rng(7)
    frames = np.stack([det.detect(photons, rng) for _ in range(50)])
    assert frames.mean() == pytest.approx(5.0, rel=0.01)
    expected_var = f * (5.0 + 0.1) + (20.0 / 60.0) ** 2
    assert frames.var() == pytest.approx(expected_var, rel=0.03)


# ----------------------------------------------------------------------------- CMOS


def test_cmos_read_noise_map_has_the_stated_median_and_rms():
    rng = np.random.default_rng(8)
    noise = lognormal_read_noise_map((300, 300), 1.0, 1.4, rng)
    assert np.median(noise) == pytest.approx(1.0, rel=0.01)
    assert math.sqrt(np.mean(noise**2)) == pytest.approx(1.4, rel=0.02)


def test_cmos_pixels_keep_their_own_read_noise():
    noise = np.ones((40, 40))
    noise[:, 20:] = 3.0
    det = IntegratingArray((40, 40), 1e-3, read_noise_e=noise)
    photons = _flat(1.0, (40, 40))
    var = det.count_variance(det.expected_counts(photons))[0]
    assert var[0, 0] == pytest.approx(2.0) and var[0, 30] == pytest.approx(10.0)
    rng = np.random.default_rng(9)
    frames = np.stack([det.detect(photons, rng)[0] for _ in range(300)])
    assert frames[:, :, :20].var() == pytest.approx(2.0, rel=0.03)
    assert frames[:, :, 20:].var() == pytest.approx(10.0, rel=0.03)


# ----------------------------------------------------------------------------- MKID readout


@pytest.mark.parametrize("cap", [1, 2, 5, 30])
def test_capped_poisson_mean_against_the_sum(cap):
    mu = np.array([0.0, 0.5, 3.0, 10.0, 80.0])
    k = np.arange(0, 400)
    brute = [(np.minimum(k, cap) * stats.poisson.pmf(k, m)).sum() for m in mu]
    np.testing.assert_allclose(capped_poisson_mean(mu, cap), brute, rtol=1e-10, atol=1e-14)


def test_mkid_count_cap_keeps_at_most_the_limit_and_its_mean():
    rate, frame = 5000.0, 1e-3  # 5 events per pixel per frame
    det = MKIDDetector((30, 30), [500.0, 1700.0], frame, max_count_rate_hz=rate)
    photons = np.stack([np.full((30, 30), 2.0), np.full((30, 30), 6.0)])
    mean = det.expected_counts(photons)
    kept = capped_poisson_mean(np.array([8.0]), 5)[0]
    np.testing.assert_allclose(mean[:, 0, 0], [2.0 * kept / 8.0, 6.0 * kept / 8.0])
    rng = np.random.default_rng(10)
    frames = np.stack([det.detect(photons, rng) for _ in range(200)])
    assert frames.sum(axis=1).max() <= 5
    np.testing.assert_allclose(frames.mean(axis=(0, 2, 3)), mean[:, 0, 0], rtol=0.01)


def test_mkid_non_paralyzable_readout_saturates_at_the_limit():
    limit = CountRateLimit(5000.0, 1e-3, "non_paralyzable")
    n = np.array([1.0, 5.0, 50.0])
    np.testing.assert_allclose(limit.kept_fraction(n) * n, n / (1 + n / 5.0))


def test_mkid_without_limit_draws_what_it_always_drew():
    det = MKIDDetector((20, 20), [1700.0], 1e-3, pixel_yield=0.9)
    photons = np.full((1, 20, 20), 3.0)
    a = det.detect(photons, np.random.default_rng(11))
    b = np.random.default_rng(11).poisson(det.expected_counts(photons)).astype(np.float64)
    np.testing.assert_array_equal(a, b)


def test_mkid_yield_removes_the_stated_fraction():
    det = MKIDDetector((200, 200), [1700.0], 1e-3, pixel_yield=0.8, rng=np.random.default_rng(12))
    assert det.alive_mask.mean() == pytest.approx(0.8, abs=0.005)


# ----------------------------------------------------------------------------- QE curves


def test_band_qe_is_the_curve_weighted_by_the_source():
    curve = QECurve(np.array([400.0, 1100.0]), np.array([1.0, 0.0]))  # linear fall
    qe = band_quantum_efficiency(curve, [750.0], [100.0])
    assert qe[0] == pytest.approx(0.5, abs=1e-6)  # a linear curve: its centre value
    # the curve's zero beyond 1100 nm: a band straddling it sees the mean of its photons
    step = QECurve(np.array([900.0, 999.999, 1000.0, 1200.0]), np.array([0.8, 0.8, 0.0, 0.0]))
    assert band_quantum_efficiency(step, [1000.0], [200.0])[0] == pytest.approx(0.4, abs=2e-3)
    red = band_quantum_efficiency(step, [1000.0], [200.0], spectrum=lambda wl: wl > 1000.0)
    assert red[0] == pytest.approx(0.0, abs=3e-3)


# ----------------------------------------------------------------------------- presets


def test_every_preset_names_a_source_for_every_number():
    names = preset_names()
    assert {"emccd_ocam2k_like", "eapd_credone_like", "mkid_today", "mkid_goal"} <= set(names)
    for name in names:
        preset = read_preset(name)
        for key in preset["detector"]:
            if key != "type":
                assert len(preset["sources"][key]) > 10, (name, key)


@pytest.mark.parametrize(
    "preset,bands,scheme",
    [
        ("emccd_ocam2k_like", [650.0], "single"),
        ("eapd_credone_like", [1650.0], "single"),
        ("qcmos_orcaquest_like", [650.0], "single"),
        ("mkid_today", [1000.0, 1300.0], "combined"),
        ("mkid_goal", [600.0, 1650.0], "combined"),
    ],
)
def test_presets_resolve_with_the_curve_qe(preset, bands, scheme):
    plan = plan_from_dict(
        small(
            wfs={"wavelengths_nm": bands}, detector={"preset": preset}, control={"scheme": scheme}
        )
    )
    qe = plan.detected_per_band / plan.photons_per_band
    assert np.all((qe > 0.05) & (qe < 1.0))
    assert plan.config.detector.preset == preset


def test_a_key_in_the_configuration_beats_the_preset_and_types_must_agree():
    plan = plan_from_dict(small(detector={"preset": "mkid_today", "dead_time_us": 0.0}))
    assert plan.detector.settings.dead_time_us == 0.0
    assert plan.detector.settings.dead_time_us == 0.0 and plan.detector.settings.pixel_yield == 0.8
    with pytest.raises(ConfigError, match=r"detector\.type"):
        plan_from_dict(small(detector={"preset": "mkid_today", "type": "ccd"}))
    with pytest.raises(ConfigError, match=r"detector\.preset.*shipped"):
        plan_from_dict(small(detector={"preset": "ocam"}))


def test_silicon_cannot_see_1700_nm():
    with pytest.raises(ConfigError, match=r"quantum_efficiency_curve.*1700"):
        plan_from_dict(small(detector={"preset": "emccd_ocam2k_like"}))


def test_frame_larger_than_the_array_or_faster_than_it_reads_is_refused():
    with pytest.raises(ConfigError, match=r"detector\.format_px"):
        plan_from_dict(small(detector={"format_px": [20, 20]}))
    with pytest.raises(ConfigError, match=r"loop\.frame_rate_hz"):
        plan_from_dict(small(detector={"max_frame_rate_hz": 500.0}))


# ----------------------------------------------------------------------------- in the sensor


def _slope_noise(detector: dict) -> np.ndarray:
    plan = plan_from_dict(small(detector=detector, control={"scheme": "single"}))
    _, optics = build_optics(plan)
    sensor = build_sensor(plan, optics, build_detector(plan))
    return sensor.slope_noise_variance()


def test_slope_noise_of_an_emccd_is_its_excess_noise_times_the_ideal():
    """Through the sensor's noise model: an EMCCD with no read noise has F^2 times the
    slope variance of a perfect photon counter reading the same photons."""
    ideal = _slope_noise({"type": "ccd"})
    emccd = _slope_noise({"type": "emccd", "em_gain": 1000.0, "em_stages": 604})
    np.testing.assert_allclose(emccd / ideal, em_excess_noise_factor(1000.0, 604), rtol=1e-9)


def test_the_photon_stream_refuses_a_count_rate_limit_it_does_not_model():
    config = small(
        detector={"type": "mkid", "max_count_rate_hz": 5000.0},
        frame_builder={"type": "fixed_count", "n_substeps": 1},
    )
    with pytest.raises(ConfigError, match=r"detector\.max_count_rate_hz"):
        plan_from_dict(config)


def test_a_configuration_that_overrides_its_preset_says_so():
    plan = plan_from_dict(small(detector={"preset": "mkid_today", "pixel_yield": 1.0}))
    assert any("pixel_yield = 1.0 (preset: 0.8)" in w for w in plan.warnings)
    assert not plan_from_dict(small(detector={"preset": "mkid_today"})).warnings


def test_info_states_the_detector_realism():
    from soapy_pwfs.interfaces.info import derived_quantities

    today = derived_quantities(plan_from_dict(small(detector={"preset": "mkid_today"})))
    d = today["detector"]
    assert (d["preset"], d["pixel_yield"], d["dead_time_us"]) == ("mkid_today", 0.8, 10.0)
    assert d["quantum_efficiency_per_band"] == pytest.approx([0.25])
    emccd = derived_quantities(
        plan_from_dict(
            small(wfs={"wavelengths_nm": [700.0]}, detector={"preset": "emccd_ocam2k_like"})
        )
    )["detector"]
    assert emccd["input_read_noise_e"] == pytest.approx(120.0 / 600.0)
    assert emccd["excess_noise_factor"] == pytest.approx(em_excess_noise_factor(600.0, 604))
    assert emccd["background_e_per_frame"] == pytest.approx(0.005 + 1.6e-3)


def test_keeping_the_positions_of_dead_pixels_keeps_their_information(tmp_path):
    """With 80 % yield, requiring all four pupils alive drops ~60 % of the slope positions
    (0.8^4 = 0.41 kept); keeping them (the dead pixel reads 0) loses only the dead
    pixels' photons: less modal noise through the calibrated reconstructor. With every
    pixel alive the two rules are the same sensor."""
    from soapy_pwfs.experiments.detector_trade import noise_operating_point

    def point(yield_, rule):
        plan = plan_from_dict(
            small(detector={"type": "mkid", "pixel_yield": yield_}, wfs={"dead_pixels": rule})
        )
        _, optics = build_optics(plan)
        sensor = build_sensor(plan, optics, build_detector(plan))
        return sensor.signals.valid.sum(), noise_operating_point(plan.config, tmp_path)

    (n_ex, ex), (n_keep, keep) = point(0.8, "exclude_position"), point(0.8, "keep_position")
    (n_all, full), (_, full2) = point(1.0, "exclude_position"), point(1.0, "keep_position")
    assert n_keep == n_all and n_ex / n_keep == pytest.approx(0.8**4, abs=0.12)
    assert keep["noise_nm2"] < 0.7 * ex["noise_nm2"]
    assert full["noise_nm2"] == full2["noise_nm2"] < keep["noise_nm2"]
