"""The error budget on a synthetic loop where every term is known.

The loop is linear: the residual is the sum of the loops driven by each input alone
(turbulence, noise, aliasing, an optical-gain error), so each term's truth is the
residual variance of its own run, on the same draws.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy import signal

from soapy_pwfs.analysis.budget_figures import plot_error_budget, plot_temporal_spectra
from soapy_pwfs.analysis.error_budget import (
    error_budget,
    fitting_variance_nm2,
    spectra_for_figure,
)
from soapy_pwfs.control.synthetic_loop import ar1_sequences, simulate_modal_loop
from soapy_pwfs.optics.geometry import circular_pupil
from soapy_pwfs.physics.dm import ModalDM, make_kl_modes
from soapy_pwfs.physics.science import ScienceCamera

FS = 1000.0
FRAMES, MODES, BURN = 8192, 24, 500
GAIN, OG, NOISE_VAR = 0.4, 0.8, 0.5


@pytest.fixture(scope="module")
def synthetic():
    rng = np.random.default_rng(21)
    w = rng.standard_normal((FRAMES + 3000, MODES))
    scale = np.linspace(3.0, 0.5, MODES)  # low orders carry more turbulence
    turbulence = scale * 0.02 * signal.lfilter([1.0], [1.0, -1.99, 0.990025], w, axis=0)[3000:]
    noise = np.sqrt(NOISE_VAR) * rng.standard_normal((FRAMES, MODES))
    aliasing = 0.6 * ar1_sequences(rng, FRAMES, MODES, 0.97, np.sqrt(1 - 0.97**2))
    og_error = 0.4 * ar1_sequences(rng, FRAMES, MODES, 0.95, np.sqrt(1 - 0.95**2))
    fitting = 40.0 + 5.0 * rng.random(FRAMES)  # nm^2 per frame outside the modes
    inputs = {"servo": (turbulence, None), "noise": (0 * turbulence, noise)}
    inputs |= {"aliasing": (0 * turbulence, aliasing), "optical_gain": (0 * turbulence, og_error)}
    truth = {
        name: np.sqrt(
            np.mean(np.sum(simulate_modal_loop(p, e, GAIN, OG).residual[BURN:] ** 2, axis=1))
        )
        for name, (p, e) in inputs.items()
    }
    truth["fitting"] = np.sqrt(np.mean(fitting[BURN:]))
    # what a pseudo-open-loop servo estimate also holds: the coloured measurement
    # errors seen as turbulence, E (aliasing + OG error) / OG
    coloured = simulate_modal_loop((aliasing + og_error) / OG, None, GAIN, OG).residual
    truth["servo_pol"] = np.sqrt(truth["servo"] ** 2 + np.mean(np.sum(coloured[BURN:] ** 2, 1)))
    run = simulate_modal_loop(turbulence, noise + aliasing + og_error, GAIN, OG)
    rms = np.sqrt(np.sum(run.residual**2, axis=1) + fitting)
    return run, rms, aliasing, truth


def test_every_term_of_the_budget_is_the_known_one(synthetic):
    run, rms, aliasing, truth = synthetic
    budget = error_budget(
        rms,
        run.residual,
        run.measured,
        GAIN,
        frame_rate_hz=FS,
        optical_gains=OG,
        burn_in_frames=BURN,
        noise_variance_nm2=NOISE_VAR,
        aliasing_modes_nm=aliasing,
    )
    assert budget.fitting == pytest.approx(truth["fitting"], rel=1e-9)
    for term in ("servo", "noise", "aliasing", "optical_gain"):
        assert getattr(budget, term) == pytest.approx(truth[term], rel=0.06), term
    assert budget.total_estimated == pytest.approx(budget.measured_quadratic, rel=0.03)
    assert budget.measured == pytest.approx(np.mean(rms[BURN:]))
    assert budget.measured_quadratic >= budget.measured
    # the commands rebuilt from the measurements are those the loop applied
    given = error_budget(
        rms,
        run.residual,
        run.measured,
        GAIN,
        frame_rate_hz=FS,
        optical_gains=OG,
        burn_in_frames=BURN,
        noise_variance_nm2=NOISE_VAR,
        aliasing_modes_nm=aliasing,
        applied_commands_nm=run.commands,
    )
    assert given.servo == pytest.approx(budget.servo, rel=1e-12)
    summary = budget.as_dict()
    assert set(summary) >= {"fitting", "servo", "noise", "aliasing", "optical_gain"}
    assert summary["frames"] == [BURN, FRAMES]


def test_fallbacks_without_the_aliasing_sequence_or_the_noise_model(synthetic):
    run, rms, _, truth = synthetic
    budget = error_budget(
        rms,
        run.residual,
        run.measured,
        GAIN,
        frame_rate_hz=FS,
        optical_gains=OG,
        burn_in_frames=BURN,
    )
    # the measurement error less its white part holds aliasing and the optical-gain error
    both = np.hypot(truth["aliasing"], truth["optical_gain"])
    assert budget.aliasing == pytest.approx(both, rel=0.08)
    assert budget.optical_gain is None
    assert "not separable" in budget.methods["optical_gain"]
    # the noise read on the measurement error's plateau
    assert budget.noise == pytest.approx(truth["noise"], rel=0.06)
    # the servo from the pseudo-open loop, what a real system has (no true modes)
    pol = error_budget(
        rms,
        run.residual,
        run.measured,
        GAIN,
        frame_rate_hz=FS,
        optical_gains=OG,
        burn_in_frames=BURN,
        noise_variance_nm2=NOISE_VAR,
        servo_from="pseudo_open_loop",
    )
    # the POL also carries the coloured measurement errors, rejected as turbulence would be
    assert pol.servo == pytest.approx(truth["servo_pol"], rel=0.06)
    assert pol.servo > 1.03 * truth["servo"]


def test_changing_gains_inside_the_analysed_frames_are_refused(synthetic):
    run, rms, _, _ = synthetic
    gains = np.full(run.measured.shape, GAIN)
    gains[1000:] = 0.3
    with pytest.raises(ValueError, match="gains change"):
        error_budget(rms, run.residual, run.measured, gains, frame_rate_hz=FS, burn_in_frames=BURN)


@pytest.mark.slow
def test_fitting_term_is_exact_for_the_packages_kl_basis():
    # KL modes orthonormal in nm RMS over the pupil (dm.py): the science camera's
    # piston-free variance is the modes' squared coefficients plus what lies outside
    pupil = circular_pupil(32, 0.14)
    modes = make_kl_modes(30, pupil, 0.14)
    dm = ModalDM(modes, pupil)
    camera = ScienceCamera(pupil, 1650.0, 2)
    rng = np.random.default_rng(22)
    inside = pupil > 0
    outside = np.zeros(pupil.shape)
    raw = rng.standard_normal(int(inside.sum()))
    flat = modes[:, inside].T
    raw -= flat @ np.linalg.lstsq(flat, raw, rcond=None)[0]  # orthogonal to the modes
    outside[inside] = 20.0 * (raw - raw.mean())
    coefficients = 30.0 * rng.standard_normal(30)
    opd = dm.opd_nm(coefficients) + outside + 7.0 * inside  # a piston on top
    rms = camera.residual_rms_nm(opd)
    projected = dm.project(opd)[None, :]
    assert projected[0] == pytest.approx(coefficients, rel=1e-4)
    assert fitting_variance_nm2(np.array([rms]), projected)[0] == pytest.approx(
        np.var(outside[inside]), rel=1e-4
    )


def test_figures_are_written(synthetic, tmp_path):
    run, rms, _, _ = synthetic
    budget = error_budget(
        rms,
        run.residual,
        run.measured,
        GAIN,
        frame_rate_hz=FS,
        optical_gains=OG,
        burn_in_frames=BURN,
    )
    path = plot_error_budget(budget.as_dict(), tmp_path / "budget.png", "synthetic")
    assert path.stat().st_size > 5000
    arrays = spectra_for_figure(
        run.residual,
        run.measured,
        run.commands,
        np.full(MODES, GAIN),
        frame_rate_hz=FS,
        optical_gains=OG,
        burn_in_frames=BURN,
    )
    assert list(arrays["modes"]) == [0, 2, 7, 23]
    # the loop rejects the lowest frequencies; the residual PSD integrates to its variance
    assert np.all(arrays["residual_psd"][:, 0] < 0.01 * arrays["pol_psd"][:, 0])
    weights = np.full(len(arrays["freqs_hz"]), arrays["freqs_hz"][1])
    weights[[0, -1]] *= 0.5
    variance = np.var(run.residual[BURN:, arrays["modes"]], axis=0)
    assert arrays["residual_psd"] @ weights == pytest.approx(variance, rel=0.05)
    path = plot_temporal_spectra(
        arrays["freqs_hz"],
        arrays["pol_psd"],
        arrays["residual_psd"],
        arrays["modes"],
        arrays["rejection_sq"],
        tmp_path / "spectra.png",
        arrays["noise_density"],
    )
    assert path.stat().st_size > 5000
