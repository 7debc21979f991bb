"""Reduced closed loops: convergence, failure of broken loops, delay, determinism."""

from __future__ import annotations

import numpy as np
import pytest

from soapy_pwfs.assembly import config_from_dict
from soapy_pwfs.assembly.build import build
from soapy_pwfs.control.integrator import Integrator
from soapy_pwfs.loop import Simulation
from tests.helpers import small


@pytest.fixture(scope="module")
def good_loop():
    config = config_from_dict(small())
    sim = Simulation(config)
    return sim, sim.run()


def test_closed_loop_converges_to_a_high_strehl(good_loop):
    sim, result = good_loop
    # Open loop at 1650 nm on 2 m with r0(1650) = 0.5 m has a short-exposure Strehl near 0.5
    # (tilt mostly); the loop must remove tilt and the low orders.
    assert result.long_exposure_strehl > 0.85
    assert np.mean(result.residual_rms_nm[50:]) < 0.5 * result.residual_rms_nm[0]
    # Marechal agrees with the measured Strehl for a well-corrected loop.
    marechal = sim.components.science.marechal(float(np.mean(result.residual_rms_nm[50:])))
    assert result.long_exposure_strehl == pytest.approx(marechal, abs=0.05)


def test_broken_loops_fail_the_same_bound(good_loop):
    sim, _ = good_loop
    components = sim.components
    bound = 0.85
    # Zero gain: open loop.
    zero = Simulation(config_from_dict(small(control={"scheme": "single", "gain": 0.0})))
    assert zero.run().long_exposure_strehl < bound
    # Wrong sign: the same components with the control matrix negated.
    original = components.control
    from dataclasses import replace

    components.control = replace(original, matrix=-original.matrix)
    try:
        assert Simulation(sim.config, components=components).run().long_exposure_strehl < bound
    finally:
        components.control = original
    # Too long a delay for gain 0.6 (an integrator with 4 frames of delay is unstable).
    slow = Simulation(config_from_dict(small(control={"scheme": "single", "delay_frames": 4})))
    assert slow.run().long_exposure_strehl < bound


def test_integrator_applies_a_measurement_delay_frames_later():
    for delay in (1, 2, 3):
        integ = Integrator(2, gain=0.5, delay_frames=delay)
        outputs = [integ.step(np.array([1.0, -2.0])).copy() for _ in range(5)]
        for k, out in enumerate(outputs):
            # after step k the commands hold the measurements of frames 0..k+1-delay
            n_applied = max(0, k + 2 - delay)
            assert np.allclose(out, 0.5 * n_applied * np.array([1.0, -2.0]))


def test_loop_delay_is_visible_in_the_residual():
    """Static turbulence: the residual stays at its open-loop value for exactly
    delay_frames frames, then the first correction lands."""
    for delay in (1, 2):
        cfg = config_from_dict(
            small(
                atmosphere={"layers": [{"fraction": 1.0, "wind_speed_m_s": 0.0}]},
                control={"scheme": "single", "delay_frames": delay, "gain": 0.5},
                loop={"frames": 6, "burn_in_frames": 0},
            )
        )
        rms = Simulation(cfg).run().residual_rms_nm
        assert np.allclose(rms[:delay], rms[0])
        assert rms[delay] < 0.8 * rms[0]


def test_same_seed_same_result_and_different_seed_differs():
    cfg = config_from_dict(
        small(
            loop={"frames": 30, "burn_in_frames": 5},
            photometry={"magnitude": 12.0},
            output={"save_modal_telemetry": True},
        )
    )
    components = build(cfg)
    a = Simulation(cfg).run()
    b = Simulation(cfg).run()
    assert np.array_equal(a.strehl, b.strehl)
    assert np.array_equal(a.measured_modes_nm, b.measured_modes_nm)
    assert np.array_equal(a.last_frames, b.last_frames)
    c = Simulation(cfg, components=components).run(seed=99)
    assert not np.array_equal(a.last_frames, c.last_frames)


def test_single_and_double_precision_loops_agree():
    """complex64 is the default; it must not change the science result: over 60 frames
    of the reduced loop the long-exposure Strehl agrees with complex128 within 1e-3.
    Photon noise is off: Poisson draws around means that differ by 1e-7 diverge."""
    results = {}
    for precision in ("single", "double"):
        cfg = config_from_dict(
            small(
                numerics={"precision": precision, "cache": False},
                loop={"frames": 60, "burn_in_frames": 20},
                detector={"photon_noise": False},
            )
        )
        results[precision] = Simulation(cfg).run()
    a, b = results["single"], results["double"]
    assert abs(a.long_exposure_strehl - b.long_exposure_strehl) < 1e-3
    assert np.allclose(a.residual_rms_nm, b.residual_rms_nm, rtol=1e-3)
