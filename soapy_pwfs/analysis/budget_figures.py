"""Figures of a run's error budget and of its temporal spectra (plain arrays in, PNG out)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # figures are files; never open a window
import matplotlib.pyplot as plt
import numpy as np

from soapy_pwfs.analysis.error_budget import TERMS
from soapy_pwfs.analysis.figures import save_and_close


def plot_error_budget(budget: Mapping[str, object], path: Path, title: str = "") -> Path:
    """Bars of the error terms (nm RMS), their quadratic sum and the measured residual.

    Parameters
    ----------
    budget : mapping
        ``ErrorBudget.as_dict()`` (a term that is None is drawn as "n/s", not
        separable).
    path : Path
        PNG to write.
    title : str
        Figure title.
    """
    names = [*TERMS, "total_estimated", "measured_quadratic"]
    labels = [*TERMS, "quadratic sum", "measured"]
    values = [budget.get(name) for name in names]
    fig, ax = plt.subplots(figsize=(6.5, 3.8))
    y = np.arange(len(names))[::-1]
    colours = ["C0"] * len(TERMS) + ["C3", "k"]
    for yi, value, colour in zip(y, values, colours, strict=True):
        if value is None:
            ax.text(0.0, yi, "  n/s (not separable)", va="center", fontsize=8, color="grey")
            continue
        ax.barh(yi, float(value), color=colour, alpha=0.8)
        ax.text(float(value), yi, f" {float(value):.1f}", va="center", fontsize=8)
    ax.set_yticks(y)
    ax.set_yticklabels(labels)
    ax.set_xlabel("residual [nm RMS]")
    frames = budget.get("frames")
    suffix = f" (frames {frames[0]}-{frames[1]})" if frames else ""
    ax.set_title((title or "Error budget") + suffix, fontsize=10)
    ax.set_xlim(0, 1.18 * max(float(v) for v in values if v is not None))
    save_and_close(fig, path)
    return Path(path)


def plot_temporal_spectra(
    freqs_hz: np.ndarray,
    pol_psd: np.ndarray,
    residual_psd: np.ndarray,
    modes: Sequence[int],
    rejection_sq: np.ndarray,
    path: Path,
    noise_density: np.ndarray | None = None,
    title: str = "",
) -> Path:
    """PSDs of pseudo-open-loop and residual modal coefficients, rejection on a second axis.

    Parameters
    ----------
    freqs_hz : numpy.ndarray
        (n_f,) frequencies, Hz.
    pol_psd, residual_psd : numpy.ndarray
        (n_shown, n_f) one-sided PSDs, nm^2/Hz.
    modes : sequence of int
        KL index of each row (0 = tip).
    rejection_sq : numpy.ndarray
        (n_shown, n_f) or (n_f,) ``|E|^2`` at each mode's effective gain.
    path : Path
        PNG to write.
    noise_density : numpy.ndarray, optional
        (n_shown,) white noise floor of each POL spectrum, nm^2/Hz (dotted lines).
    title : str
        Figure title.
    """
    f = np.asarray(freqs_hz)
    shown = f > 0  # log axes
    e2 = np.broadcast_to(np.asarray(rejection_sq), np.shape(pol_psd))
    fig, ax = plt.subplots(figsize=(7.5, 4.8))
    ax2 = ax.twinx()
    for i, mode in enumerate(modes):
        colour = f"C{i % 10}"
        ax.loglog(f[shown], pol_psd[i][shown], color=colour, lw=1.2, label=f"KL {mode} POL")
        ax.loglog(f[shown], residual_psd[i][shown], color=colour, lw=0.9, ls="--")
        if noise_density is not None:
            ax.axhline(noise_density[i], color=colour, lw=0.6, ls=":")
        ax2.loglog(f[shown], e2[i][shown], color=colour, lw=0.7, alpha=0.5)
    ax.set_xlabel("frequency [Hz]")
    ax.set_ylabel("PSD [nm$^2$/Hz]  (solid: POL, dashed: residual, dotted: noise)")
    ax2.set_ylabel("rejection |E|$^2$ (thin)")
    ax.legend(fontsize=7, loc="lower left")
    ax.set_title(title or "Temporal spectra of modal coefficients", fontsize=10)
    save_and_close(fig, path)
    return Path(path)
