"""The temporal PSD convention: one-sided density that integrates to the variance, the
prewhitened estimate and the white-noise plateau."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import signal

from soapy_pwfs.control.synthetic_loop import ar1_sequences
from soapy_pwfs.control.temporal_psd import (
    modal_spectra,
    quadrature_weights,
    segment_length,
    welch_psd,
)

FS = 1000.0


def test_psd_integrates_to_the_windowed_mean_square_and_the_variance():
    rng = np.random.default_rng(3)
    x = 3.0 * rng.standard_normal((4096, 20))
    freqs, psd = welch_psd(x, FS, 128)
    weights = quadrature_weights(128, FS)
    assert weights.sum() == pytest.approx(FS / 2)
    # exactly Welch's windowed mean square (Parseval per segment) ...
    window = signal.get_window("hann", 128)
    starts = range(0, 4096 - 128 + 1, 64)
    mean_square = np.mean(
        [np.sum((window[:, None] * x[s : s + 128]) ** 2, axis=0) for s in starts], axis=0
    ) / np.sum(window**2)
    assert np.allclose(psd @ weights, mean_square, rtol=1e-12)
    # ... hence the variance (9), and a white sequence reads 2 var / f_s in every bin
    assert np.mean(psd @ weights) == pytest.approx(9.0, rel=0.02)
    assert np.mean(psd, axis=0) == pytest.approx(np.full(len(freqs), 2 * 9.0 / FS), rel=0.08)


def test_psd_of_an_ar1_sequence_is_its_analytic_spectrum():
    rng = np.random.default_rng(4)
    a = 0.9
    x = ar1_sequences(rng, 8192, 32, a, 1.0)
    freqs, psd = welch_psd(x, FS, 256)
    analytic = 2.0 / FS / np.abs(1 - a * np.exp(-2j * np.pi * freqs / FS)) ** 2
    mean = psd.mean(axis=0)
    assert np.allclose(mean[2:], analytic[2:], rtol=0.06)
    # and both integrate to the AR(1) variance 1 / (1 - a^2)
    weights = quadrature_weights(256, FS)
    assert np.mean(psd @ weights) == pytest.approx(1 / (1 - a * a), rel=0.03)
    spectra = modal_spectra(x, FS, 256)
    assert np.mean(spectra.psd() @ spectra.weights_hz) == pytest.approx(1 / (1 - a * a), rel=0.05)


def test_prewhitening_removes_the_window_leakage_of_a_steep_spectrum():
    # f^-6 at high frequency (turbulence modes fall as f^-17/3): the Hann window's
    # leakage dominates the direct estimate, not the one made on first differences
    rng = np.random.default_rng(5)
    a = 0.98
    w = rng.standard_normal((6096, 16))
    x = signal.lfilter([1.0], [1.0, -3 * a, 3 * a * a, -(a**3)], w, axis=0)[2000:]
    freqs, direct = welch_psd(x, FS, 128)
    analytic = 2.0 / FS / np.abs(1 - a * np.exp(-2j * np.pi * freqs / FS)) ** 6
    pre = modal_spectra(x, FS, 128).psd()
    band = (freqs >= 30) & (freqs <= 250)
    assert np.all(direct.mean(0)[band] / analytic[band] > 1.8)  # twice too high and more
    assert np.allclose(pre.mean(0)[band], analytic[band], rtol=0.3)


def test_plateau_reads_the_white_noise_under_a_turbulence_like_spectrum():
    rng = np.random.default_rng(6)
    a = 0.98
    w = rng.standard_normal((8192 + 2000, 24))
    turbulence = 0.05 * signal.lfilter([1.0], [1.0, -2 * a, a * a], w, axis=0)[2000:]
    sigma2 = 0.5
    spectra = modal_spectra(turbulence + np.sqrt(sigma2) * rng.standard_normal(w[2000:].shape), FS)
    assert np.mean(spectra.plateau()) * FS / 2 == pytest.approx(sigma2, rel=0.03)
    # pure white noise: differences / Q are flat in every bin, the lowest included (with
    # |1 - z^-1|^2 instead of Q the first bins would read 50 % high)
    white = modal_spectra(rng.standard_normal((8192, 64)), FS)
    flat = np.mean(white.difference_psd / white.white_response, axis=0) * FS / 2
    assert np.allclose(flat[1:], 1.0, rtol=0.05)
    naive = np.mean(white.difference_psd[:, 1] / white.difference_filter[1]) * FS / 2
    assert naive > 1.3


def test_pooled_spectra_average_neighbouring_modes():
    rng = np.random.default_rng(7)
    spectra = modal_spectra(rng.standard_normal((512, 9)), FS, 64)
    pooled = spectra.pooled(1)
    assert np.allclose(pooled.difference_psd[4], spectra.difference_psd[3:6].mean(0))
    assert np.allclose(pooled.difference_psd[0], spectra.difference_psd[:2].mean(0))
    assert spectra.pooled(0) is spectra


def test_too_few_frames_for_a_psd_are_refused():
    assert segment_length(1000) == 128
    assert segment_length(100) == 50
    with pytest.raises(ValueError, match="too few"):
        segment_length(12)
