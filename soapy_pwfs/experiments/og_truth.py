"""On-line optical gains against the feedback-free truth around the same residuals.

For each magnitude: a closed loop (plain ``combined`` reconstruction, the estimator
tracking, ``control.optical_gain_compensation: estimate``) keeps its residual OPD at a
few late frames; around each residual, :func:`sensitivity_gains` push-pulls a set of
KL modes and reconstructs each band with its own pseudo-inverse (no feedback). The
truth is the mean over the snapshots; the estimate is the estimator's gain at the last
frame. Writes ``og_truth.csv`` (mode, magnitude, band, estimate, truth) and a figure.

    python -m soapy_pwfs.experiments.og_truth conf/og/mkid_800_1700.yaml \
        --magnitudes 8 13 15 --frames 300 --signal dm_steps --out docs/figures
"""

from __future__ import annotations

import argparse
import csv
from pathlib import Path

import numpy as np

from soapy_pwfs.analysis.optical_gains import sensitivity_gains
from soapy_pwfs.assembly import load_config
from soapy_pwfs.loop import Simulation

DEFAULT_MODES = (0, 5, 16, 40, 80, 120, 160, 200, 250, 305, 400, 480)


def estimator_vs_truth(
    path, magnitudes, frames, modes, n_snapshots=3, amplitude_nm=10.0, signal="dm_steps"
):
    """Rows (magnitude, band, mode, estimate, truth) and the last gains per magnitude."""
    rows, curves = [], {}
    for mag in magnitudes:
        cfg = load_config(
            path,
            {
                "photometry.magnitude": float(mag),
                "control.optical_gain_compensation": "estimate",
                "control.optical_gain_signal": signal,
            },
        )
        sim = Simulation(cfg)
        c = sim.components
        snaps = tuple(frames - 1 - 40 * i for i in range(n_snapshots))
        result = sim.run(frames=frames, keep_residuals_at=snaps)
        estimate = result.estimated_optical_gains[-1]
        curves[mag] = estimate
        slices = c.sensor.channel_slices
        modes_here = [m for m in modes if m < c.dm.n_modes]
        for b, rows_b in enumerate(slices):
            band_cm = np.zeros((c.dm.n_modes, c.sensor.n_slopes))
            band_cm[:, rows_b] = np.linalg.pinv(c.interaction[rows_b])
            truth = np.mean(
                [
                    sensitivity_gains(c.sensor, c.dm, band_cm, snap, amplitude_nm, modes_here)
                    for snap in result.residual_snapshots.values()
                ],
                axis=0,
            )
            for m, t in zip(modes_here, truth, strict=True):
                rows.append((mag, cfg.wfs.wavelengths_nm[b], m, float(estimate[b, m]), float(t)))
        print(f"magnitude {mag}: Strehl {result.long_exposure_strehl:.3f}", flush=True)
    return rows, curves


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("config")
    parser.add_argument("--magnitudes", type=float, nargs="+", default=[8.0, 13.0, 15.0])
    parser.add_argument("--frames", type=int, default=300)
    parser.add_argument("--out", default="docs/figures")
    parser.add_argument("--signal", default="dm_steps", choices=("band_ratio", "dm_steps"))
    args = parser.parse_args(argv)
    config = load_config(args.config)
    rows, curves = estimator_vs_truth(
        args.config, args.magnitudes, args.frames, DEFAULT_MODES, signal=args.signal
    )
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    stem = f"og_estimator_vs_truth_{args.signal}"
    with open(out / f"{stem}.csv", "w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(["magnitude", "band_nm", "mode", "estimated_gain", "sensitivity_gain"])
        writer.writerows(rows)
    plot(rows, curves, config.wfs.wavelengths_nm, out / f"{stem}.png")
    return 0


def plot(rows, curves, wavelengths, path):
    """One panel per magnitude: estimated curve per band, truth as circles."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    table = np.array(rows, dtype=float)
    mags = sorted(curves)
    fig, axes = plt.subplots(1, len(mags), figsize=(4.2 * len(mags), 3.6), squeeze=False)
    for ax, mag in zip(axes[0], mags, strict=True):
        for b, w in enumerate(wavelengths):
            (line,) = ax.plot(curves[mag][b], lw=0.9, label=f"{w:g} nm estimate")
            sel = (table[:, 0] == mag) & (table[:, 1] == w)
            ax.plot(table[sel, 2], table[sel, 4], "o", mfc="none", color=line.get_color())
        ax.plot([], [], "ko", mfc="none", label="push-pull truth")
        ax.set_title(f"magnitude {mag:g}")
        ax.set_xlabel("KL mode")
        ax.set_ylim(0, 1.15)
        ax.axhline(1, color="grey", ls=":", lw=0.8)
    axes[0, 0].set_ylabel("optical gain")
    axes[0, 0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


if __name__ == "__main__":
    raise SystemExit(main())
