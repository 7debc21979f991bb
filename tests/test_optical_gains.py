"""Optical gains from telemetry: the estimator, and a loop in the linear regime."""

from __future__ import annotations

import numpy as np

from soapy_pwfs.analysis.optical_gains import optical_gains, run_optical_gains
from soapy_pwfs.assembly import config_from_dict
from soapy_pwfs.interfaces.info import derived_quantities
from soapy_pwfs.interfaces.outputs import write_run
from soapy_pwfs.loop import Simulation
from tests.helpers import small


def test_estimator_recovers_a_known_gain_through_noise():
    rng = np.random.default_rng(0)
    true = rng.standard_normal((4000, 3)) * [1.0, 5.0, 20.0]
    measured = true * [0.3, 0.8, 1.0] + 0.2 * rng.standard_normal((4000, 3))
    assert np.allclose(optical_gains(true, measured), [0.3, 0.8, 1.0], atol=0.02)


def test_open_loop_telemetry_gains_are_one_in_the_linear_regime(tmp_path):
    """Open loop (gain 0) and weak turbulence: measured = true, gain 1 per mode. (In
    closed loop the same fit is biased low by feedback of aliasing and noise, which is
    why sensitivity_gains exists; see docs/model_choices.md.)"""
    cfg = config_from_dict(
        small(
            atmosphere={"r0_500nm_m": 2.0},
            control={"scheme": "single", "gain": 0.0},
            wfs={
                "wavelengths_nm": [1000.0],
                "detector_pupil_px": 16,
                "oversampling": 2,
                "modulation_arcsec": 0.3,
            },
            photometry={"magnitude": 2.0},
            loop={"frames": 200, "burn_in_frames": 50},
            output={"save_modal_telemetry": True, "figures": False},
        )
    )
    sim = Simulation(cfg)
    out = write_run(
        tmp_path / "run", sim.components, sim.run(), derived_quantities(cfg), figures=False
    )
    csv, png = run_optical_gains(out, modes=(5,))
    table = np.loadtxt(csv, delimiter=",", skiprows=1)
    assert abs(np.median(table[:, 1]) - 1.0) < 0.03
    # aliasing scatters the weakest (highest) modes; the low orders are clean
    assert np.all(np.abs(table[:20, 1] - 1.0) < 0.25)
    assert png.exists()


def test_sensitivity_gains_fall_with_residual_and_more_at_short_wavelength():
    """Around a flat wavefront the gains are 1 (the calibration point). A residual of
    ~100 nm RMS lowers them, and lowers them more at 600 nm than at 1700 nm, where the
    same OPD is a smaller phase (the paper's mode-16 gains: 0.33 at 500, 0.93 at 1700)."""
    from soapy_pwfs.analysis.optical_gains import sensitivity_gains
    from soapy_pwfs.assembly.build import build

    results = {}
    for wave in (600.0, 1700.0):
        cfg = config_from_dict(
            small(
                wfs={
                    "wavelengths_nm": [wave],
                    "detector_pupil_px": 16,
                    "oversampling": 2,
                    "modulation_arcsec": 0.3,
                },
                dm={"n_modes": 20},
                numerics={"cache": False},
            )
        )
        c = build(cfg)
        rng = np.random.default_rng(3)
        n = c.pupil.shape[0]
        k = np.hypot(*np.meshgrid(np.fft.fftfreq(n), np.fft.fftfreq(n)))
        rough = np.fft.ifft2(np.fft.fft2(rng.standard_normal((n, n))) * (k > 0.15)).real
        background = 100.0 * rough / rough[c.pupil > 0].std()
        modes = np.arange(2, 12)
        flat = sensitivity_gains(c.sensor, c.dm, c.control.matrix, np.zeros((n, n)), modes=modes)
        assert np.allclose(flat, 1.0, atol=1e-3)
        results[wave] = np.median(
            sensitivity_gains(c.sensor, c.dm, c.control.matrix, background, modes=modes)
        )
    assert results[1700.0] < 1.0
    assert results[600.0] < results[1700.0] - 0.1
