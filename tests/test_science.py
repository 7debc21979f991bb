"""Strehl ratio: flat wavefront, Marechal regime, long exposure."""

from __future__ import annotations

import numpy as np
import pytest

from soapy_pwfs.optics.geometry import circular_pupil
from soapy_pwfs.physics.science import ScienceCamera


def smooth_opd(n, rms_nm, seed):
    rng = np.random.default_rng(seed)
    k = np.hypot(*np.meshgrid(np.fft.fftfreq(n), np.fft.fftfreq(n)))
    field = np.fft.ifft2(np.fft.fft2(rng.standard_normal((n, n))) * ((k > 0.03) & (k < 0.2))).real
    pupil = circular_pupil(n, 0.14) > 0
    field -= field[pupil].mean()
    return rms_nm * field / field[pupil].std()


def test_flat_wavefront_has_strehl_one():
    cam = ScienceCamera(circular_pupil(64, 0.14), 1650.0)
    assert cam.strehl(np.zeros((64, 64))) == pytest.approx(1.0, abs=1e-12)


@pytest.mark.parametrize("rms_nm", [30.0, 60.0, 90.0])
def test_small_aberrations_follow_marechal(rms_nm):
    """S = exp(-sigma^2) holds to ~2 % for sigma < 0.35 rad (here 0.11-0.34 rad)."""
    cam = ScienceCamera(circular_pupil(64, 0.14), 1650.0)
    values = [cam.strehl(smooth_opd(64, rms_nm, s)) for s in range(5)]
    expected = cam.marechal(rms_nm)
    assert np.mean(values) == pytest.approx(expected, rel=0.02)
    assert cam.residual_rms_nm(smooth_opd(64, rms_nm, 0)) == pytest.approx(rms_nm, rel=1e-9)


def test_piston_and_tilt_do_not_change_instantaneous_strehl_but_jitter_lowers_long_exposure():
    n = 64
    cam = ScienceCamera(circular_pupil(n), 1650.0, padding=4)
    x = (np.arange(n) + 0.5 - n / 2) / n
    tilt = np.broadcast_to(1650.0 * 2 * x[None, :], (n, n))  # 2 lambda/D, whole pixels at padding 4
    assert cam.strehl(tilt + 500.0) == pytest.approx(1.0, abs=1e-9)
    for sign in (1, -1, 1, -1):
        cam.record(sign * tilt)
    assert cam.long_exposure_strehl == pytest.approx(0.5, abs=0.02)


def test_burn_in_frames_are_excluded():
    cam = ScienceCamera(circular_pupil(32), 1650.0, burn_in_frames=2)
    big = smooth_opd(32, 400.0, 1)
    cam.record(big)
    cam.record(big)
    cam.record(np.zeros((32, 32)))
    assert cam.long_exposure_strehl == pytest.approx(1.0)
    assert len(cam.strehl_history) == 3
