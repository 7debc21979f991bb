"""Figures and tables of the optical-gain studies (issue 13) from sweep result tables.

    python -m soapy_pwfs.analysis.og_figures magnitude runs/og_magnitude runs/og_magnitude_dm \
        docs/figures
    python -m soapy_pwfs.analysis.og_figures truth docs/figures/og_estimator_vs_truth_dm_steps.csv
    python -m soapy_pwfs.analysis.og_figures nband docs/figures \
        2:runs/og_magnitude_s4,runs/og_magnitude_dm 3:runs/nband3 5:runs/nband5
"""

from __future__ import annotations

import csv
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np


def read_results(sweep_dir: Path) -> list[dict]:
    """Rows of a sweep's ``results.csv``."""
    with open(Path(sweep_dir) / "results.csv") as handle:
        return list(csv.DictReader(handle))


def _by_variant(rows: list[dict], x_shift: float) -> dict[str, dict[float, list[float]]]:
    out: dict[str, dict[float, list[float]]] = {}
    for row in rows:
        mag = round(float(row["photometry.magnitude"]) - x_shift, 2)
        out.setdefault(row["variant"], {}).setdefault(mag, []).append(
            float(row["long_exposure_strehl"])
        )
    return out


def curves(rows: list[dict], x_shift: float = 0.0) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """variant -> (magnitudes - x_shift, mean long-exposure Strehl), sorted by magnitude."""
    return {
        v: (np.array(sorted(d)), np.array([np.mean(d[m]) for m in sorted(d)]))
        for v, d in _by_variant(rows, x_shift).items()
    }


def spread(rows: list[dict]) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """variant -> (number of atmospheres, standard deviation of the Strehl) per magnitude."""
    return {
        v: (
            np.array([len(d[m]) for m in sorted(d)]),
            np.array([np.std(d[m], ddof=1) if len(d[m]) > 1 else np.nan for m in sorted(d)]),
        )
        for v, d in _by_variant(rows, 0.0).items()
    }


def magnitude_at_strehl(mags: np.ndarray, strehl: np.ndarray, level: float) -> float:
    """Faintest magnitude with Strehl >= level, interpolated linearly (nan if never)."""
    above = strehl >= level
    if not above.any():
        return float("nan")
    i = int(np.flatnonzero(above)[-1])
    if i == len(mags) - 1:
        return float(mags[-1])  # still above at the faintest point: a lower bound
    m0, m1, s0, s1 = mags[i], mags[i + 1], strehl[i], strehl[i + 1]
    return float(m0 + (s0 - level) * (m1 - m0) / (s0 - s1))


def magnitude_figure(sweep_dirs: list[Path], out_dir: Path, levels=(0.8, 0.6)) -> list[Path]:
    """Strehl vs magnitude per variant (rows of several sweeps), with a CSV of the points
    and of the faintest magnitude keeping each Strehl level."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    unique = list({row["point_id"]: row for d in sweep_dirs for row in read_results(d)}.values())
    data = curves(unique)
    stats = spread(unique)
    out_dir = Path(out_dir)
    fig, ax = plt.subplots(figsize=(6.5, 4.2))
    for name, (m, s) in sorted(data.items()):
        ax.errorbar(
            m,
            s,
            yerr=np.nan_to_num(stats[name][1]),
            marker="o",
            ms=4,
            capsize=3,
            label=f"{name} ({stats[name][0].min()} atm.)",
        )
    ax.set_xlabel("guide-star magnitude (equal flux per band)")
    ax.set_ylabel("long-exposure Strehl at 1650 nm")
    ax.set_ylim(0, 1)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    png = out_dir / "og_strehl_vs_magnitude.png"
    fig.tight_layout()
    fig.savefig(png, dpi=100)
    plt.close(fig)
    table = out_dir / "og_strehl_vs_magnitude.csv"
    with open(table, "w", newline="") as handle:
        w = csv.writer(handle)
        w.writerow(
            [
                "variant",
                "magnitude",
                "n_atmospheres",
                "strehl_mean",
                "strehl_std",
                *[f"magnitude_at_strehl_{x}" for x in levels],
            ]
        )
        for name, (m, s) in sorted(data.items()):
            at = [f"{magnitude_at_strehl(m, s, x):.2f}" for x in levels]
            n, sd = stats[name]
            for mi, si, ni, di in zip(m, s, n, sd, strict=True):
                w.writerow([name, f"{mi:g}", ni, f"{si:.4f}", f"{di:.4f}", *at])
    return [png, table]


def nband_figure(out_dir: Path, sweeps: list[tuple[int, list[Path]]]) -> list[Path]:
    """Strehl vs 2-band-equivalent magnitude for N bands, R = inf solid, R = 30 dashed."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(14, 4), sharey=True)
    rows_out = []
    for n, sweep in sweeps:
        shift = 2.5 * np.log10(n / 2)
        rows = list({r["point_id"]: r for d in sweep for r in read_results(d)}.values())
        for name, (m, s) in curves(rows, shift).items():
            if name in ("og-dm-reconstructor", "og-dm-Rinf"):
                ax = axes[1]
            elif name in ("og-dm-integrator", "og-dm-integrator-Rinf"):
                ax = axes[2]
            elif name in ("combined", "combined-Rinf", "combined-R30"):
                ax = axes[0]
            elif name == "summed" and n == 2:
                for a in axes:
                    a.plot(m, s, "k:", marker="s", ms=3, label="summed (CCD), 2 bands")
                rows_out += [(n, name, f"{mi:g}", f"{si:.4f}") for mi, si in zip(m, s, strict=True)]
                continue
            else:
                continue
            style = "--" if "R30" in name else "-"
            ax.plot(
                m,
                s,
                style,
                marker="o",
                ms=4,
                color=f"C{[2, 3, 5].index(n)}",
                label=f"{n} bands, {'R = 30' if 'R30' in name else 'R = inf'}",
            )
            rows_out += [(n, name, f"{mi:g}", f"{si:.4f}") for mi, si in zip(m, s, strict=True)]
    for ax, title in zip(
        axes,
        ("combined", "OG-compensated reconstructor (dm_steps)", "OG modal integrator (dm_steps)"),
        strict=True,
    ):
        ax.set_title(title)
        ax.set_xlabel("magnitude of the 2-band flux (equal total flux)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    axes[0].set_ylabel("long-exposure Strehl at 1650 nm")
    png = Path(out_dir) / "og_nband.png"
    fig.tight_layout()
    fig.savefig(png, dpi=100)
    plt.close(fig)
    table = Path(out_dir) / "og_nband.csv"
    with open(table, "w", newline="") as handle:
        w = csv.writer(handle)
        w.writerow(["n_bands", "variant", "magnitude_2band_equivalent", "strehl"])
        w.writerows(rows_out)
    return [png, table]


def truth_table(csv_path: Path) -> list[tuple]:
    """(magnitude, band, mean estimate - truth, mean |error|, max |error|) per band."""
    with open(csv_path) as handle:
        rows = list(csv.DictReader(handle))
    out = []
    for mag in sorted({float(r["magnitude"]) for r in rows}):
        for band in sorted({float(r["band_nm"]) for r in rows}):
            sel = [r for r in rows if float(r["magnitude"]) == mag and float(r["band_nm"]) == band]
            err = np.array([float(r["estimated_gain"]) - float(r["sensitivity_gain"]) for r in sel])
            out.append((mag, band, err.mean(), np.abs(err).mean(), np.abs(err).max()))
    return out


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if args[0] == "magnitude":
        print(magnitude_figure([Path(a) for a in args[1:-1]], Path(args[-1])))
    elif args[0] == "truth":
        print("| magnitude | band | bias | mean abs error | max abs error |")
        print("|---|---|---|---|---|")
        for mag, band, bias, mean, worst in truth_table(Path(args[1])):
            print(f"| {mag:g} | {band:g} nm | {bias:+.3f} | {mean:.3f} | {worst:.3f} |")
    elif args[0] == "nband":
        pairs = [a.split(":", 1) for a in args[2:]]  # N:sweep_dir[,sweep_dir...]
        print(
            nband_figure(
                Path(args[1]), [(int(n), [Path(p) for p in d.split(",")]) for n, d in pairs]
            )
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())


def plot_estimated_gains(
    path: Path,
    gains: np.ndarray,
    wavelengths_nm: Sequence[float],
    truth: np.ndarray | None = None,
    truth_modes: np.ndarray | None = None,
    title: str = "On-line optical gains",
) -> Path:
    """Figure of estimated gains per mode (and the truth where given)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.5, 4))
    modes = np.arange(gains.shape[-1])
    for b, w in enumerate(wavelengths_nm):
        (line,) = ax.plot(modes, gains[b], lw=1.0, label=f"{w:g} nm estimated")
        if truth is not None and truth_modes is not None:
            ax.plot(truth_modes, truth[b], "o", ms=4, color=line.get_color(), mfc="none")
    if truth is not None:
        ax.plot([], [], "ko", mfc="none", ms=4, label="push-pull around the residual")
    ax.axhline(1.0, color="grey", ls=":", lw=0.8)
    ax.set_xlabel("KL mode")
    ax.set_ylabel("optical gain")
    ax.set_ylim(0, 1.1)
    ax.set_title(title)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)
