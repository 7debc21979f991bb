"""Transfer functions of the modal integrator against the package's own time-domain loop."""

from __future__ import annotations

import math

import numpy as np
import pytest

from soapy_pwfs.control.loop_transfer import (
    closed_loop,
    gain_limit,
    implied_margins,
    is_stable,
    modulus_margin,
    noise_gain,
    noise_transfer,
    open_loop,
    rejection,
    stability_limit,
)
from soapy_pwfs.control.synthetic_loop import simulate_modal_loop

FS = 1000.0


def _steady_response(sequence: np.ndarray, cycles: int, window: int) -> complex:
    """Complex amplitude of the ``cycles``-per-``window`` sinusoid in the last window."""
    tail = sequence[-window:]
    k = np.arange(len(sequence))[-window:]
    return complex(2.0 / window * np.sum(tail * np.exp(-2j * np.pi * cycles * k / window)))


@pytest.mark.parametrize(("delay", "leak", "gain", "og"), [(1, 0.0, 0.5, 1.0), (2, 0.05, 0.7, 0.6)])
def test_rejection_and_noise_transfer_are_the_time_domain_loop(delay, leak, gain, og):
    # a sinusoid through the Integrator loop: the steady residual is E (turbulence) or
    # N = -H / OG (measurement error) times the input, amplitude and phase
    window, frames = 256, 2048
    k = np.arange(frames)
    for cycles in (3, 25, 90):
        wave = np.cos(2 * np.pi * cycles * k / window)[:, None]
        f = cycles / window * FS
        kwargs = {"frame_rate_hz": FS, "delay_frames": delay, "leak": leak}
        turbulence = simulate_modal_loop(wave, None, gain, og, delay, leak).residual[:, 0]
        expected_e = complex(rejection(f, gain * og, **kwargs))
        assert _steady_response(turbulence, cycles, window) == pytest.approx(expected_e, abs=1e-9)
        noise = simulate_modal_loop(0 * wave, wave, gain, og, delay, leak).residual[:, 0]
        expected_n = complex(noise_transfer(f, gain * og, optical_gain=og, **kwargs))
        assert _steady_response(noise, cycles, window) == pytest.approx(expected_n, abs=1e-9)


def test_rejection_and_closed_loop_add_to_one_and_e_is_one_over_one_plus_l():
    f = np.linspace(1.0, 500.0, 50)
    for delay, leak in ((1, 0.0), (3, 0.02)):
        kw = {"frame_rate_hz": FS, "delay_frames": delay, "leak": leak}
        e, h, ol = rejection(f, 0.4, **kw), closed_loop(f, 0.4, **kw), open_loop(f, 0.4, **kw)
        assert np.allclose(e + h, 1.0)
        assert np.allclose(e, 1.0 / (1.0 + ol))


def test_stability_limits_of_the_issue_and_the_time_domain_loop():
    # d = 1: pole 1 - G (stable for G < 2); d = 2: G < 1
    assert stability_limit(1) == 2.0
    assert stability_limit(2) == pytest.approx(1.0, abs=1e-9)
    assert stability_limit(1, leak=0.1) == pytest.approx(1.9)
    for delay in (1, 2, 3):
        limit = stability_limit(delay)
        assert is_stable(0.98 * limit, delay) and not is_stable(1.02 * limit, delay)
        # the Integrator loop's impulse response decays below the limit, grows above
        impulse = np.zeros((400, 1))
        impulse[0] = 1.0
        for factor, grows in ((0.95, False), (1.05, True)):
            r = simulate_modal_loop(impulse, None, factor * limit, 1.0, delay).residual[:, 0]
            assert (np.max(np.abs(r[-50:])) > 1.0) == grows


def test_modulus_margin_at_one_frame_is_one_minus_half_the_gain():
    gains = np.array([0.2, 0.6, 1.0, 1.5])
    assert np.allclose(modulus_margin(gains, 1), 1.0 - gains / 2, atol=1e-6)
    assert gain_limit(0.5, 1) == pytest.approx(1.0, abs=1e-9)
    # two frames of delay: the limit sits below the stability limit, and the margin is met
    limit = gain_limit(0.5, 2)
    assert 0.3 < limit < stability_limit(2)
    assert modulus_margin(limit, 2) == pytest.approx(0.5, abs=1e-6)
    # the margin's guarantees: at d = 1, G = 1 has gain margin 2 (>= 1 / (1 - 0.5))
    guaranteed = implied_margins(0.5)
    assert guaranteed["gain_margin"] == pytest.approx(2.0)
    assert stability_limit(1) / gain_limit(0.5, 1) >= guaranteed["gain_margin"] - 1e-9
    assert guaranteed["phase_margin_deg"] == pytest.approx(math.degrees(2 * math.asin(0.25)))


@pytest.mark.parametrize(("delay", "leak"), [(1, 0.0), (2, 0.0), (3, 0.05)])
def test_noise_gain_is_the_time_domain_noise_variance(delay, leak):
    gains = np.array([0.1, 0.3])
    if delay == 1 and leak == 0.0:
        assert np.allclose(noise_gain(gains, delay, leak), gains / (2 - gains), rtol=1e-10)
    impulse = np.zeros((3000, 1))
    impulse[0] = 1.0
    for g in gains:
        r = simulate_modal_loop(0 * impulse, impulse, g, 1.0, delay, leak).residual[:, 0]
        assert noise_gain(g, delay, leak) == pytest.approx(np.sum(r * r), rel=1e-8)


def test_noise_free_part_of_the_cost_identity():
    # |H|^2 - |E|^2 averages to -1 over frequency for any causal loop: the reason the
    # optimal gain does not depend on the white noise level (modal_gains docstring)
    f = np.linspace(0.0, 500.0, 40001)[1:-1]
    for delay, leak, g in ((1, 0.0, 0.7), (2, 0.0, 0.3), (3, 0.03, 0.2)):
        kw = {"frame_rate_hz": FS, "delay_frames": delay, "leak": leak}
        diff = np.abs(closed_loop(f, g, **kw)) ** 2 - np.abs(rejection(f, g, **kw)) ** 2
        assert np.mean(diff) == pytest.approx(-1.0, abs=1e-3)
