"""On-line optical gains from the bands and the reconstruction that uses them (issue 13)."""

from __future__ import annotations

import numpy as np
import pytest

from soapy_pwfs.assembly import config_from_dict
from soapy_pwfs.assembly.build import build
from soapy_pwfs.control.og_compensation import GainCompensation
from soapy_pwfs.control.og_estimator import (
    BandOpticalGainEstimator,
    gain_model,
    kappa_from_ratios,
)
from soapy_pwfs.errors import ConfigError
from soapy_pwfs.loop import Simulation
from tests.helpers import small

WAVES = (800.0, 1700.0)


def _two_band(**sections):
    base = {
        "wfs": {"wavelengths_nm": list(WAVES), "detector_pupil_px": 16, "oversampling": 2},
        "control": {"scheme": "combined"},
        "dm": {"n_modes": 30},
        "numerics": {"cache": False},
    }
    for key, value in sections.items():
        base.setdefault(key, {}).update(value)
    return config_from_dict(small(**base))


class _Fixed:
    """An estimator stand-in that returns given gains."""

    def __init__(self, gains):
        self.gains = np.asarray(gains, dtype=float)

    def update(self, band_modes):
        return self.gains


def test_model_ratio_inverts_to_kappa():
    kappa = np.array([0.0, 500.0, 3000.0, 12000.0])
    g = gain_model(kappa, (500.0, 1100.0, 1700.0))
    assert np.allclose(g[:, 0], 1.0)
    assert np.all(g[0, 1:] < g[1, 1:]) and np.all(g[1, 1:] < g[2, 1:])
    assert np.allclose(kappa_from_ratios(g / g[2], (500.0, 1100.0, 1700.0), 2), kappa)


def _synthetic_frames(rng, kappa, n_frames, noise_nm, t_rms):
    g = gain_model(kappa, WAVES)
    t = rng.standard_normal((n_frames, len(kappa))) * np.asarray(t_rms)
    noise = rng.standard_normal((n_frames, 2, len(kappa))) * noise_nm
    return t[:, None, :] * g[None] + noise, g


def test_estimator_tracks_an_injected_gain_change_through_noise():
    """20 modes, true amplitudes 30 -> 5 nm RMS, photon noise 3 nm RMS per band. The
    gains drop (kappa 200 -> 2000 nm^2, 800 nm gain 0.99 -> 0.88) at frame 1500; three
    time constants later every mode's estimate is within 0.06 of the new truth (the
    largest error over 10 noise seeds was 0.056). Without the photon-noise correction
    the faintest modes read at least 0.1 too low."""
    rng = np.random.default_rng(4)
    t_rms = np.linspace(30.0, 5.0, 20)
    var = np.full((2, 20), 3.0**2)
    before, g0 = _synthetic_frames(rng, np.full(20, 200.0), 1500, 3.0, t_rms)
    after, g1 = _synthetic_frames(rng, np.full(20, 2000.0), 1500, 3.0, t_rms)
    est = BandOpticalGainEstimator(WAVES, var, time_constant_frames=150, mode_pooling=2)
    blind = BandOpticalGainEstimator(WAVES, 0 * var, time_constant_frames=150, mode_pooling=2)
    for frame in before:
        est.update(frame)
    assert np.abs(est.gains - g0).max() < 0.06
    assert np.abs(est.gains - g1).max() > 0.1  # the change is larger than the tolerance
    for k, frame in enumerate(after):
        est.update(frame)
        blind.update(frame)
        if k == 3 * 150:
            assert np.abs(est.gains - g1).max() < 0.06
    assert np.abs(est.gains - g1).max() < 0.06
    assert np.all(blind.gains[0, -3:] < g1[0, -3:] - 0.1)


def test_estimator_gives_one_in_the_linear_regime():
    """Weak turbulence (r0 = 5 m on 2 m, 18 nm RMS), open loop so the modes carry
    signal: every mode's on-line gain is 1 within 0.03 in both bands (photon noise on).
    In closed loop the same residual reads lower (docs/optical_gains.md: aliasing fed
    back by the loop decorrelates the bands)."""
    cfg = _two_band(
        atmosphere={"r0_500nm_m": 5.0},
        photometry={"magnitude": 2.0},
        control={
            "optical_gain_compensation": "estimate",
            "optical_gain_time_constant_frames": 50,
            "optical_gain_signal": "band_ratio",
            "gain": 0.0,
        },
        loop={"frames": 120, "burn_in_frames": 50},
    )
    result = Simulation(cfg).run()
    assert np.mean(result.residual_rms_nm[50:]) < 30
    gains = result.estimated_optical_gains[-1]
    assert gains.shape == (2, 30)
    assert np.all(np.abs(gains - 1.0) < 0.03), gains.min()


def test_estimator_sees_the_short_band_lose_gain_in_closed_loop():
    """r0 = 0.5 m, closed loop (~30 nm RMS): the 800 nm gains are estimated below the
    1700 nm ones."""
    cfg = _two_band(
        atmosphere={"r0_500nm_m": 0.5},
        photometry={"magnitude": 2.0},
        control={
            "optical_gain_compensation": "estimate",
            "optical_gain_time_constant_frames": 50,
            "optical_gain_signal": "band_ratio",
            "gain": 0.5,
        },
        loop={"frames": 120, "burn_in_frames": 50},
    )
    gains = Simulation(cfg).run().estimated_optical_gains[-1]
    assert np.median(gains[0]) < np.median(gains[1]) - 0.2
    assert np.all(gains <= 1.0)


@pytest.mark.parametrize("scheme", ["combined", "weighted"])
def test_compensated_reconstructor_with_unit_gains_equals_the_scheme(scheme):
    c = build(_two_band(control={"scheme": scheme}))
    w = 1.0 / np.sqrt(c.sensor.slope_noise_variance()) if scheme == "weighted" else None
    comp = GainCompensation(
        c.sensor.channel_slices, c.interaction, _Fixed(np.ones((2, 30))), "reconstructor", w
    )
    rng = np.random.default_rng(0)
    for _ in range(3):
        s = c.interaction @ rng.standard_normal(30) * 20 + 1e-4 * rng.standard_normal(
            c.interaction.shape[0]
        )
        comp.update(s)
        expected = c.control.matrix @ s
        assert np.allclose(
            comp.reconstruct(s), expected, rtol=1e-4, atol=1e-4 * np.abs(expected).max()
        )


def test_compensated_reconstructor_undoes_known_band_gains():
    """Slopes made with per-band gains G_b: the compensated estimate recovers the true
    amplitudes, the plain combined one is biased low by the gain-weighted mean."""
    c = build(_two_band())
    rows = c.sensor.channel_slices
    g = np.stack([np.linspace(0.3, 0.6, 30), np.linspace(0.95, 0.8, 30)])
    comp = GainCompensation(rows, c.interaction, _Fixed(g), "reconstructor", update_every=1)
    t = np.random.default_rng(1).standard_normal(30) * 20
    s = np.concatenate([c.interaction[r] @ (gb * t) for r, gb in zip(rows, g, strict=True)])
    comp.update(s)
    assert np.allclose(comp.reconstruct(s), t, rtol=1e-3, atol=1e-3 * np.abs(t).max())
    plain = c.control.matrix @ s
    assert np.all(np.abs(plain / t) < 0.97)
    # integrator mode: the factor is 1 / effective gain, the effective gain between
    # the two bands' gains
    integ = GainCompensation(rows, c.interaction, _Fixed(g), "integrator")
    integ.update(s)
    eff = integ.effective_gain()
    assert np.all(eff > g[0]) and np.all(eff < g[1])
    assert np.allclose(integ.integrator_gain_factor(), 1 / np.clip(eff, 0.25, 1))


def test_estimate_only_leaves_the_loop_unchanged():
    base = _two_band(loop={"frames": 60, "burn_in_frames": 20})
    tracked = _two_band(
        control={"optical_gain_compensation": "estimate"}, loop={"frames": 60, "burn_in_frames": 20}
    )
    a = Simulation(base).run()
    b = Simulation(tracked).run()
    assert np.array_equal(a.strehl, b.strehl)
    assert a.estimated_optical_gains is None and b.estimated_optical_gains.shape == (60, 2, 30)
    # the compensation's per-band estimates are the telemetry's, from the same matrices
    # (a run without it computes them on its own, on a side thread)
    assert np.array_equal(a.band_measured_modes_nm, b.band_measured_modes_nm)


def test_compensation_takes_one_band_matrix_per_band():
    c = build(_two_band())
    rows = c.sensor.channel_slices
    given = [np.linalg.pinv(c.interaction[r]) for r in rows]
    comp = GainCompensation(rows, c.interaction, _Fixed(np.ones((2, 30))), band_matrices=given)
    for kept, matrix in zip(comp.band_matrices, given, strict=True):
        assert np.array_equal(kept, matrix.astype(np.float32))
    with pytest.raises(ValueError, match="1 band matrices for 2 bands"):
        GainCompensation(rows, c.interaction, _Fixed(np.ones((2, 30))), band_matrices=given[:1])


def test_compensation_needs_separate_bands():
    with pytest.raises(ConfigError, match=r"control\.optical_gain_compensation"):
        config_from_dict(small(control={"optical_gain_compensation": "reconstructor"}))
    with pytest.raises(ConfigError, match="svd_truncate_count"):
        _two_band(control={"optical_gain_compensation": "integrator", "svd_truncate_count": 2})


def _toy_loop(rng, g, n_frames, loop_gain=0.5, noise=2.0, alias=20.0):
    """Scalar closed loops, one per mode: the residual t integrates turbulence steps w
    minus DM steps; each band measures g_b t + slowly varying band-specific aliasing +
    white noise; the loop averages the bands. Returns per-frame band measurements and
    the DM step applied at each frame."""
    n_bands, n_modes = g.shape
    t = np.zeros(n_modes)
    a = np.zeros((n_bands, n_modes))
    step = np.zeros(n_modes)
    frames, steps = [], []
    for _ in range(n_frames):
        t = t + rng.standard_normal(n_modes) * 3.0 - step
        a = 0.999 * a + np.sqrt(1 - 0.999**2) * alias * rng.standard_normal(a.shape)
        m = g * t + a + noise * rng.standard_normal(a.shape)
        frames.append(m)
        steps.append(step)
        step = loop_gain * m.mean(axis=0)
    return np.array(frames), np.array(steps)


def test_dm_steps_estimator_is_immune_to_fed_back_aliasing():
    """In closed loop, aliasing that differs between bands and varies slowly is fed back
    into the residual: the bands' measurements decorrelate and the band-ratio estimate
    reads far too low (here 0.003 for 0.9). The response to the loop's own DM steps
    recovers the gains within 0.08 (noise 2 nm, aliasing 20 nm RMS, 10000 frames, time
    constant 5000; largest error over 4 seeds 0.074, statistical)."""
    from soapy_pwfs.control.og_estimator import DMStepGainEstimator

    rng = np.random.default_rng(2)
    g = gain_model(np.linspace(300.0, 3000.0, 10), WAVES)
    frames, steps = _toy_loop(rng, g, 10000)
    noise_var = np.full(g.shape, 4.0)
    ratio = BandOpticalGainEstimator(WAVES, noise_var, time_constant_frames=5000, mode_pooling=0)
    probe = DMStepGainEstimator(
        WAVES, 0.5 * noise_var / 2, time_constant_frames=5000, mode_pooling=0
    )
    for m, dc in zip(frames, steps, strict=True):
        ratio.update(m)
        probe.update(m, dc)
    assert np.abs(probe.gains - g).max() < 0.08, np.abs(probe.gains - g).max()
    assert np.abs(ratio.gains - g).max() > 0.5
    with pytest.raises(ValueError, match="DM command step"):
        probe.update(frames[0])


def test_dm_steps_in_closed_loop_match_the_push_pull_truth():
    """Closed loop, r0 = 0.5 m on 2 m (~30 nm RMS): the feedback-free push-pull gains
    around the loop's own residuals are ~0.99; the dm_steps estimate agrees within 0.15
    for every mode and band and within 0.05 in the median (its statistical error over
    120 frames), where the band-ratio estimate reads ~0.4 at 800 nm."""
    from soapy_pwfs.analysis.optical_gains import sensitivity_gains

    control = {
        "optical_gain_compensation": "estimate",
        "optical_gain_time_constant_frames": 50,
        "optical_gain_signal": "dm_steps",
        "gain": 0.5,
    }
    cfg = _two_band(
        atmosphere={"r0_500nm_m": 0.5},
        photometry={"magnitude": 2.0},
        control=control,
        loop={"frames": 120, "burn_in_frames": 50},
        numerics={"fft_planner": "estimate"},
    )
    sim = Simulation(cfg)
    c = sim.components
    result = sim.run(keep_residuals_at=(79, 119))
    estimate = result.estimated_optical_gains[-1]
    for b, rows in enumerate(c.sensor.channel_slices):
        cm = np.zeros((30, c.sensor.n_slopes))
        cm[:, rows] = np.linalg.pinv(c.interaction[rows])
        truth = np.mean(
            [sensitivity_gains(c.sensor, c.dm, cm, s) for s in result.residual_snapshots.values()],
            axis=0,
        )
        error = np.abs(estimate[b] - truth)
        assert error.max() < 0.15 and np.median(error) < 0.05, (error.max(), np.median(error))


def test_magnitude_at_a_strehl_level_interpolates_the_faint_crossing():
    from soapy_pwfs.analysis.og_figures import magnitude_at_strehl

    mags = np.array([8.0, 13.0, 15.0])
    strehl = np.array([0.9, 0.85, 0.65])
    assert magnitude_at_strehl(mags, strehl, 0.75) == pytest.approx(14.0)
    assert magnitude_at_strehl(mags, strehl, 0.6) == 15.0  # still above: a lower bound
    assert np.isnan(magnitude_at_strehl(mags, strehl, 0.95))


def test_optical_gain_compensation_is_refused_on_the_photon_stream():
    with pytest.raises(ConfigError, match=r"control\.optical_gain_compensation"):
        config_from_dict(
            {
                "wfs": {"wavelengths_nm": [800.0, 1700.0]},
                "control": {"scheme": "combined", "optical_gain_compensation": "integrator"},
                "frame_builder": {"type": "fixed_count"},
            }
        )
