"""Statistics checks of the broadband CCD model."""

from __future__ import annotations

import numpy as np
import pytest

from soapy_pwfs.detectors.ccd import CCDDetector


def test_bands_summed_into_one_plane():
    det = CCDDetector((3, 4), 1e-3)
    photons = np.random.default_rng(0).uniform(0.0, 50.0, size=(5, 3, 4))
    counts = det.expected_counts(photons)
    assert counts.shape == (1, 3, 4)
    np.testing.assert_allclose(counts[0], photons.sum(axis=0), rtol=1e-12)
    assert det.alive_mask.shape == (3, 4) and det.alive_mask.all()


def test_qe_applied_scalar_and_per_band():
    photons = np.full((3, 2, 2), 100.0)
    assert np.allclose(
        CCDDetector((2, 2), 1e-3, quantum_efficiency=0.4).expected_counts(photons), 120.0
    )
    det = CCDDetector((2, 2), 1e-3, quantum_efficiency=[1.0, 0.5, 0.0])
    np.testing.assert_allclose(det.expected_counts(photons), 150.0)
    with pytest.raises(ValueError, match="quantum_efficiency"):
        det.expected_counts(np.ones((2, 2, 2)))


def test_dark_current():
    det = CCDDetector((2, 2), 0.5, dark_current_e_s=8.0)
    np.testing.assert_allclose(det.expected_counts(np.zeros((2, 2, 2))), 4.0)


def test_read_noise_variance_adds_to_poisson():
    read_noise, level = 3.0, 20.0
    det = CCDDetector((8, 8), 1e-3, read_noise_e=read_noise)
    photons = np.full((2, 8, 8), level / 2)
    rng = np.random.default_rng(1)
    frames = np.stack([det.detect(photons, rng) for _ in range(2000)])
    mean = frames.mean()
    var = frames.var(axis=0, ddof=1).mean()
    # 128 000 samples: the standard error of the variance is ~0.4 % of 29 e-^2.
    assert mean == pytest.approx(level, abs=0.1)
    assert var == pytest.approx(level + read_noise**2, rel=0.03)
    # Without read noise the same frames are pure Poisson integers.
    quiet = CCDDetector((8, 8), 1e-3)
    qframes = np.stack([quiet.detect(photons, rng) for _ in range(2000)])
    assert np.array_equal(qframes, np.round(qframes))
    assert qframes.var(axis=0, ddof=1).mean() == pytest.approx(level, rel=0.03)
    assert np.array_equal(quiet.detect(np.zeros_like(photons), rng), np.zeros((1, 8, 8)))


def test_same_seed_same_frame():
    det = CCDDetector((4, 4), 1e-3, read_noise_e=2.0)
    photons = np.full((1, 4, 4), 10.0)
    a = det.detect(photons, np.random.default_rng(5))
    b = det.detect(photons, np.random.default_rng(5))
    assert np.array_equal(a, b)


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"read_noise_e": -1.0}, "read_noise_e"),
        ({"quantum_efficiency": 1.5}, "quantum_efficiency"),
        ({"dark_current_e_s": -0.1}, "dark_current_e_s"),
        ({"frame_time_s": 0.0}, "frame_time_s"),
    ],
)
def test_bad_parameters_raise(kwargs, name):
    args = {"shape": (2, 2), "frame_time_s": 1e-3}
    args.update(kwargs)
    with pytest.raises(ValueError, match=name):
        CCDDetector(**args)
