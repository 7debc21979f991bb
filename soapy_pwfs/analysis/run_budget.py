"""The error budget and temporal spectra of one run, from its telemetry.

:func:`~soapy_pwfs.analysis.error_budget.error_budget` works on frames at constant
gains; a run with optimised gains changes them at every update, so the budget analyses
the longest stretch of constant gains after the burn-in. The optical gains it divides
by are those the optimiser used (the probe's or the compensation's) when it ran, else
the closed-loop regression of the measured on the true modes, pooled over neighbouring
modes. The noise term uses the loop's photon-noise model (the slope noise through the
control matrix).
"""

from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np

from soapy_pwfs.analysis.error_budget import error_budget, spectra_for_figure
from soapy_pwfs.assembly.build import Components
from soapy_pwfs.control.pseudo_open_loop import rebuild_commands
from soapy_pwfs.runtime.telemetry import LoopResult

#: Fewest constant-gain frames a budget is made from (two 128-frame PSD segments).
MIN_BUDGET_FRAMES = 256
#: Neighbouring KL modes on each side pooled by the regression optical gains.
OG_POOLING = 5


def gains_per_frame(components: Components, result: LoopResult) -> np.ndarray:
    """(frames, modes) integrator gain of each frame's step."""
    ctl = components.config.control
    n_frames, n_modes = result.measured_modes_nm.shape
    gains = np.full((n_frames, n_modes), ctl.gain)
    updates = result.modal_gain_updates
    if updates is not None:
        for k, g in zip(updates["gain_update_frames"], updates["gain_updates"], strict=True):
            gains[int(k) :] = g
    return gains


def _constant_stretch(gains: np.ndarray, burn_in: int) -> tuple[int, int]:
    """The longest run of frames >= ``burn_in`` with the same gains: (start, end)."""
    n = len(gains)
    changes = [0] + [k for k in range(1, n) if not np.array_equal(gains[k], gains[k - 1])]
    bounds = [*changes, n]
    stretches = [(max(a, burn_in), b) for a, b in itertools.pairwise(bounds)]
    return max(stretches, key=lambda ab: ab[1] - ab[0])


def _regression_optical_gains(true: np.ndarray, measured: np.ndarray) -> np.ndarray:
    r, m = true.astype(float), measured.astype(float)
    cross, power = np.sum(m * r, axis=0), np.sum(r * r, axis=0)
    kernel = np.ones(2 * OG_POOLING + 1)
    pooled = np.convolve(cross, kernel, "same") / np.maximum(
        np.convolve(power, kernel, "same"), 1e-30
    )
    return np.clip(pooled, 0.05, 1.5)


def _optical_gains(result: LoopResult, start: int, end: int) -> tuple[np.ndarray, str]:
    updates = result.modal_gain_updates
    if updates is not None and len(updates["gain_update_og"]):
        return updates["gain_update_og"][-1], "the optimiser's (probe or compensation)"
    if result.budget_optical_gains is not None:
        return (
            np.clip(result.budget_optical_gains, 0.05, 1.5),
            "ideal probe around residuals of the analysed frames",
        )
    og = _regression_optical_gains(
        result.true_modes_nm[start:end], result.measured_modes_nm[start:end]
    )
    return og, "regression of measured on true modes, pooled over 11 modes"


def run_error_budget(components: Components, result: LoopResult) -> dict | None:
    """``error_budget_nm`` of summary.json (None without modal telemetry).

    Returns
    -------
    dict or None
        The terms (nm RMS), ``frames`` analysed, ``methods``, and how the optical
        gains and gains were taken; ``note`` instead when the run is too short.
    """
    if result.true_modes_nm is None or result.measured_modes_nm is None:
        return None
    config = components.config
    ctl = config.control
    n_frames = min(len(result.residual_rms_nm), len(result.measured_modes_nm))
    gains = gains_per_frame(components, result)[:n_frames]
    start, end = _constant_stretch(gains, config.loop.burn_in_frames)
    if end - start < MIN_BUDGET_FRAMES:
        return {
            "note": f"not estimated: {end - start} frames at constant gains after the "
            f"burn-in, fewer than {MIN_BUDGET_FRAMES}"
        }
    og, og_source = _optical_gains(result, start, end)
    variance = components.sensor.slope_noise_variance()
    if not config.detector.photon_noise:
        variance = np.zeros_like(variance)
    budget = error_budget(
        result.residual_rms_nm[:end],
        result.true_modes_nm[:end],
        result.measured_modes_nm[:end],
        gains[:end],
        frame_rate_hz=config.loop.frame_rate_hz,
        optical_gains=og,
        delay_frames=ctl.delay_frames,
        leak=ctl.leak,
        burn_in_frames=start,
        noise_variance_nm2=(components.control.matrix**2) @ variance,
    ).as_dict()
    budget["optical_gains_from"] = og_source
    budget["gains"] = "optimized" if result.modal_gain_updates is not None else "fixed"
    if ctl.optical_gain_compensation == "integrator":
        budget["note"] = (
            "approximate: the on-line compensation changes the integrator gains every "
            "frame, the budget takes control.gain"
        )
    return budget


def write_budget_figures(
    out_dir: Path, components: Components, result: LoopResult, budget: dict | None
) -> list[Path]:
    """``error_budget.png`` and ``temporal_spectra.png`` of a run (none without telemetry)."""
    if budget is None or "frames" not in budget:
        return []
    # matplotlib only when figures are drawn
    from soapy_pwfs.analysis.budget_figures import plot_error_budget, plot_temporal_spectra

    config = components.config
    ctl = config.control
    start, end = budget["frames"]
    gains = gains_per_frame(components, result)
    commands = rebuild_commands(result.measured_modes_nm, gains, ctl.delay_frames, ctl.leak)
    og, _ = _optical_gains(result, start, end)
    spectra = spectra_for_figure(
        result.true_modes_nm[:end],
        result.measured_modes_nm[:end],
        commands[:end],
        gains[end - 1],
        frame_rate_hz=config.loop.frame_rate_hz,
        optical_gains=og,
        delay_frames=ctl.delay_frames,
        leak=ctl.leak,
        burn_in_frames=start,
    )
    title = f"{config.name}: frames {start}-{end}, {budget['gains']} gains"
    return [
        plot_error_budget(budget, out_dir / "error_budget.png", title),
        plot_temporal_spectra(
            spectra["freqs_hz"],
            spectra["pol_psd"],
            spectra["residual_psd"],
            spectra["modes"],
            spectra["rejection_sq"],
            out_dir / "temporal_spectra.png",
            spectra["noise_density"],
            title,
        ),
    ]
