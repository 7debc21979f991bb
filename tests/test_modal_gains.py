"""Modal gain optimisation against brute-force scans of the package's own loop.

The optimiser sees the closed-loop telemetry of ONE run at a bootstrap gain; the brute
force simulates the loop at a fine grid of gains on the same turbulence and noise draws.
Many modes with the same statistics (their spectra pooled) keep the comparison free of
estimation noise.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy import optimize, signal

from soapy_pwfs.control.loop_transfer import gain_limit, noise_gain, rejection
from soapy_pwfs.control.modal_gains import (
    ModalGainOptimizer,
    band_combination,
    combination_noise_variance,
    combination_optical_gain,
    model_noise_density,
    noise_density,
    optimal_band_weights,
    optimal_gains,
)
from soapy_pwfs.control.pseudo_open_loop import pseudo_open_loop, rebuild_commands
from soapy_pwfs.control.synthetic_loop import (
    ar1_sequences,
    residual_mean_square,
    simulate_modal_loop,
)
from soapy_pwfs.control.temporal_psd import modal_spectra

FRAMES, MODES = 8192, 32
SKIP = 200  # frames of the brute force's start-up transient


def _brute_force(phi, noise, og, delay, leak, guess, span=0.35, points=71):
    """Best gain of a fine scan on the same draws (parabola through the 5 best)."""
    gains = guess * np.linspace(1 - span, 1 + span, points)
    ms = residual_mean_square(phi, noise, gains, og, delay, leak, skip_frames=SKIP).mean(axis=1)
    i = int(np.argmin(ms))
    assert 2 <= i <= points - 3, "scan too narrow: the optimum is at its edge"
    c = np.polyfit(gains[i - 2 : i + 3], ms[i - 2 : i + 3], 2)
    return -c[1] / (2 * c[0]), float(ms[i])


def _optimised_from_one_run(phi, noise, og, delay, leak, bootstrap_gain, **kwargs):
    run = simulate_modal_loop(phi, noise, bootstrap_gain, og, delay, leak)
    pol = pseudo_open_loop(run.measured, run.commands, og)
    spectra = modal_spectra(pol, 1000.0, leak=leak).pooled(phi.shape[1])  # same statistics
    return optimal_gains(spectra, delay_frames=delay, leak=leak, optical_gains=og, **kwargs)


def _mean_square_at(phi, noise, gain, og, delay, leak=0.0):
    return float(residual_mean_square(phi, noise, [gain], og, delay, leak, skip_frames=SKIP).mean())


def _analytic_optimum(a, noise_var, delay, leak=0.0):
    """Minimum of integral |E|^2 S_AR1 + noise_var * noise gain, from the known spectra."""
    nu = np.linspace(0.0, 0.5, 20001)
    s_ar1 = 1.0 / np.abs(1 - a * np.exp(-2j * np.pi * nu)) ** 2  # two-sided, unit innovation

    def cost(g):
        e2 = np.abs(rejection(nu, g, frame_rate_hz=1.0, delay_frames=delay, leak=leak)) ** 2
        return 2 * np.trapezoid(e2 * s_ar1, nu) + noise_var * noise_gain(g, delay, leak)

    return optimize.minimize_scalar(cost, bounds=(0.01, 0.99), method="bounded").x


@pytest.fixture(scope="module")
def ar1_draws():
    rng = np.random.default_rng(19)
    phi = ar1_sequences(rng, FRAMES, MODES, 0.99, 1.0)
    noise = 2.0 * rng.standard_normal((FRAMES, MODES))
    return phi, noise


@pytest.mark.parametrize(("delay", "bootstrap"), [(1, 0.6), (2, 0.15)])
def test_optimiser_finds_the_brute_force_optimum_of_ar1_turbulence_and_white_noise(
    ar1_draws, delay, bootstrap
):
    # the must-show: gain within 2 % of the brute-force scan, residual within 1 %
    phi, noise = ar1_draws
    solution = _optimised_from_one_run(phi, noise, 1.0, delay, 0.0, bootstrap)
    g_opt = float(solution.gains[0])
    known = _analytic_optimum(0.99, 4.0, delay)
    g_best, ms_best = _brute_force(phi, noise, 1.0, delay, 0.0, known)
    assert g_opt == pytest.approx(g_best, rel=0.02)
    assert _mean_square_at(phi, noise, g_opt, 1.0, delay) <= 1.01 * ms_best
    # and the brute force agrees with the optimum of the known spectra
    assert g_best == pytest.approx(known, rel=0.03)
    assert not solution.at_upper_bound[0] and not solution.at_lower_bound[0]
    # the bootstrap gain was far from it: the optimiser moved
    assert abs(bootstrap / g_opt - 1) > 0.4


def test_optical_gain_below_one_gives_the_gain_divided_by_it(ar1_draws):
    phi, noise = ar1_draws
    og = 0.5
    solution = _optimised_from_one_run(phi, noise, og, 1, 0.0, 0.6)
    g_opt = float(solution.gains[0])
    # the loop depends on g OG only: the optimum of OG = 1 divided by OG ...
    known = _analytic_optimum(0.99, 4.0 / og**2, 1)
    assert g_opt == pytest.approx(known / og, rel=0.02)
    assert solution.effective_gains[0] == pytest.approx(og * g_opt)
    # ... and the brute force of the OG = 0.5 loop
    g_best, ms_best = _brute_force(phi, noise, og, 1, 0.0, known / og)
    assert g_opt == pytest.approx(g_best, rel=0.02)
    assert _mean_square_at(phi, noise, g_opt, og, 1) <= 1.01 * ms_best


def test_leaky_integrator_optimum_matches_the_brute_force(ar1_draws):
    phi, noise = ar1_draws
    leak = 0.02
    solution = _optimised_from_one_run(phi, noise, 1.0, 1, leak, 0.5)
    g_best, ms_best = _brute_force(phi, noise, 1.0, 1, leak, _analytic_optimum(0.99, 4.0, 1, leak))
    assert solution.gains[0] == pytest.approx(g_best, rel=0.02)
    assert _mean_square_at(phi, noise, solution.gains[0], 1.0, 1, leak) <= 1.01 * ms_best


def _smooth_turbulence(rng, frames, modes):
    # two poles at 0.995: a spectrum falling as f^-4 (turbulence-like, unlike AR(1)'s f^-2)
    w = rng.standard_normal((frames + 3000, modes))
    return 0.01 * signal.lfilter([1.0], [1.0, -2 * 0.995, 0.995**2], w, axis=0)[3000:]


@pytest.mark.parametrize("delay", [1, 2])
def test_noise_free_case_reaches_the_margin_and_noise_pushes_the_gain_down(delay):
    rng = np.random.default_rng(8)
    phi = _smooth_turbulence(rng, 4096, 8)
    free = _optimised_from_one_run(phi, None, 1.0, delay, 0.0, 0.3)
    assert np.all(free.at_upper_bound)
    assert free.gains == pytest.approx(np.full(8, gain_limit(0.5, delay)), rel=1e-3)
    # a looser margin lets it go higher
    looser = _optimised_from_one_run(phi, None, 1.0, delay, 0.0, 0.3, modulus_margin=0.3)
    assert looser.gains[0] > 1.2 * free.gains[0]
    gains = []
    for sigma in (0.05, 0.3, 2.0, 10.0):
        noise = sigma * rng.standard_normal(phi.shape)
        gains.append(float(_optimised_from_one_run(phi, noise, 1.0, delay, 0.0, 0.3).gains[0]))
    assert np.all(np.diff(gains) < 0), gains
    assert gains[-1] < 0.1


def test_the_noise_floor_splits_the_cost_but_hardly_moves_the_gain(ar1_draws):
    phi, noise = ar1_draws
    run = simulate_modal_loop(phi, noise, 0.3, 1.0, 1)
    spectra = modal_spectra(pseudo_open_loop(run.measured, run.commands), 1000.0).pooled(MODES)
    plateau = optimal_gains(spectra)
    results = [
        optimal_gains(spectra, noise_floor="model", noise_variance_nm2=v) for v in (0.01, 4.0, 12.0)
    ]
    for result in results:
        assert result.gains[0] == pytest.approx(plateau.gains[0], rel=0.005)
    # the split is what moves: the true variance (4) gives the right noise term
    true_noise = 4.0 * noise_gain(results[1].effective_gains[0])
    assert results[1].noise_nm2[0] == pytest.approx(true_noise, rel=1e-6)
    assert results[2].noise_nm2[0] > 2.5 * results[1].noise_nm2[0]
    assert results[2].servo_nm2[0] < results[1].servo_nm2[0]
    # the plateau sees the noise (the AR(1) tail adds a little: it is white-ish too)
    assert plateau.noise_nm2[0] == pytest.approx(true_noise, rel=0.15)


def test_noise_floor_from_the_plateau_the_model_or_the_larger():
    rng = np.random.default_rng(9)
    phi = _smooth_turbulence(rng, 8192, 16)
    photon, extra = 0.2, 0.3  # extra: white error the model does not know (hot pixels)
    pol = phi + np.sqrt(photon + extra) * rng.standard_normal(phi.shape)
    spectra = modal_spectra(pol, 1000.0)
    og = 0.8
    model = noise_density(spectra, og, photon * og**2, "model")
    assert model == pytest.approx(np.full(16, model_noise_density(photon * og**2, og, 1000.0)))
    assert model[0] == pytest.approx(2 * photon / 1000.0)
    plateau = noise_density(spectra, og, floor="plateau")
    assert np.mean(plateau) == pytest.approx(2 * (photon + extra) / 1000.0, rel=0.03)
    larger = noise_density(spectra, og, photon * og**2, "max")
    assert np.all(larger == np.maximum(model, plateau))
    with pytest.raises(ValueError, match="needs noise_variance_nm2"):
        noise_density(spectra, og, floor="model")


def test_pseudo_open_loop_is_the_turbulence_plus_the_noise_over_the_optical_gain():
    rng = np.random.default_rng(10)
    phi = ar1_sequences(rng, 600, 5, 0.95, 1.0)
    noise = 0.3 * rng.standard_normal(phi.shape)
    og = np.array([1.0, 0.8, 0.5, 0.3, 0.9])
    gains = np.array([0.2, 0.5, 0.9, 1.4, 0.4])
    for delay, leak in ((1, 0.0), (2, 0.01), (3, 0.0)):
        run = simulate_modal_loop(phi, noise, gains, og, delay, leak)
        pol = pseudo_open_loop(run.measured, run.commands, og)
        assert np.allclose(pol, phi + noise / og, rtol=0, atol=1e-12)
        # the command of the previous frame is not the right one: the alignment matters
        shifted = pseudo_open_loop(run.measured[1:], run.commands[:-1], og)
        assert np.max(np.abs(shifted - (phi + noise / og)[1:])) > 0.05


def test_rebuilt_commands_are_the_integrators_bit_for_bit():
    rng = np.random.default_rng(11)
    phi = ar1_sequences(rng, 300, 4, 0.95, 1.0)
    noise = 0.5 * rng.standard_normal(phi.shape)
    for gains, delay, leak in ((0.6, 1, 0.0), (np.array([0.1, 0.3, 0.6, 1.2]), 2, 0.05)):
        run = simulate_modal_loop(phi, noise, gains, 0.7, delay, leak)
        rebuilt = rebuild_commands(run.measured, gains, delay, leak)
        assert np.array_equal(rebuilt, run.commands)
    # a gain that changes (an on-line update at frame 100): gains per frame
    schedule = np.where(np.arange(300)[:, None] < 100, 0.6, np.array([0.2, 0.4, 0.8, 1.0]))
    run = simulate_modal_loop(
        phi, noise, 0.6, 0.7, 1, gain_schedule=lambda k, m, a: schedule[k] if k == 100 else None
    )
    assert np.array_equal(rebuild_commands(run.measured, schedule), run.commands)


def test_band_weighting_is_part_of_the_optimum():
    # two bands see the same residual with different optical gains and noises; the
    # integrator acts on sum_b w_b m_b. The optimiser tunes the gain of any fixed
    # combination (with its effective OG); the combination w ~ OG / v is the best one.
    rng = np.random.default_rng(12)
    frames, modes = 8192, 16
    phi = ar1_sequences(rng, frames, modes, 0.99, 1.0)
    og = np.array([0.4, 0.9])[:, None] * np.ones((2, modes))
    var = np.array([1.0, 4.0])[:, None] * np.ones((2, modes))
    noises = np.sqrt(var)[:, None, :] * rng.standard_normal((2, frames, modes))

    def combination(u):
        # gain-unbiased: (1 - u) m_1 / OG_1 + u m_2 / OG_2
        return np.stack([(1 - u) / og[0], u / og[1]])

    def best_residual(weights):
        """(optimised gain from one bootstrap run, its mean square, brute-force best)."""
        g_eff = combination_optical_gain(weights, og)
        noise = band_combination(noises, weights)  # the combined estimate's noise
        solution = _optimised_from_one_run(phi, noise, g_eff, 1, 0.0, 0.3)
        g = float(solution.gains[0])
        return g, _mean_square_at(phi, noise, g, g_eff, 1), noise, g_eff

    optimal = optimal_band_weights(og, var)
    assert combination_optical_gain(optimal, og) == pytest.approx(np.ones(modes))
    u_star = float(optimal[1, 0] * og[1, 0])
    assert u_star == pytest.approx(0.2025 / 0.3625)
    residuals = {}
    for u in (0.2, 0.4, u_star, 0.75, 0.9):
        g, ms, noise, g_eff = best_residual(combination(u))
        residuals[u] = ms
        if u == 0.4:  # a fixed combination: the optimiser finds its brute-force gain
            g_best, ms_best = _brute_force(phi, noise, g_eff, 1, 0.0, g)
            assert g == pytest.approx(g_best, rel=0.02)
            assert ms <= 1.01 * ms_best
    assert min(residuals, key=residuals.get) == u_star
    assert residuals[0.2] > 1.05 * residuals[u_star]
    # the noise of the optimal combination is the smallest possible at unit OG
    v_star = combination_noise_variance(optimal, var)[0]
    assert v_star == pytest.approx(1.0 / (0.16 + 0.2025))
    for u in (0.2, 0.4, 0.75, 0.9):
        assert combination_noise_variance(combination(u), var)[0] > v_star


def _online(phi, noise, seed_note=None, **kwargs):
    optimizer = ModalGainOptimizer(phi.shape[1], **kwargs)
    run = simulate_modal_loop(phi, noise, optimizer.gains, 1.0, 1, gain_schedule=optimizer.observe)
    return optimizer, run


def test_online_optimiser_bootstraps_then_converges_to_the_brute_force_gain(ar1_draws):
    phi, noise = ar1_draws
    settings = {
        "bootstrap_gain": 0.8,
        "bootstrap_frames": 1024,
        "update_frames": 2048,
        "mode_pooling": MODES,
    }
    optimizer, run = _online(phi, noise, **settings)
    assert [frame for frame, _ in optimizer.updates] == [1023, 3071, 5119, 7167]
    g_best, ms_best = _brute_force(phi, noise, 1.0, 1, 0.0, _analytic_optimum(0.99, 4.0, 1))
    for _, gains in optimizer.updates:
        assert gains == pytest.approx(np.full(MODES, g_best), rel=0.03)
    # the residual after the first update is the optimum's, before it the bootstrap's
    after = np.mean(run.residual[1100:] ** 2)
    before = np.mean(run.residual[SKIP:1024] ** 2)
    assert after == pytest.approx(ms_best, rel=0.05)
    assert before > 1.1 * after
    # same draws, same gains
    again, _ = _online(phi, noise, **settings)
    assert all(
        np.array_equal(a[1], b[1]) for a, b in zip(again.updates, optimizer.updates, strict=True)
    )


def test_online_optimiser_refuses_frames_out_of_order_and_too_short_a_bootstrap():
    optimizer = ModalGainOptimizer(3, bootstrap_frames=64, update_frames=64)
    optimizer.observe(0, np.zeros(3), np.zeros(3))
    with pytest.raises(ValueError, match="in order"):
        optimizer.observe(2, np.zeros(3), np.zeros(3))
    with pytest.raises(ValueError, match="fewer than 32 frames"):
        ModalGainOptimizer(3, bootstrap_frames=40, settle_frames=20)
