"""N contiguous MKID bins over one spectrum: Strehl vs magnitude, R = 30 against R = inf.

Reads the sweeps of ``conf/og/nband_{1,2,3,5}_contiguous.yaml`` (350-1850 nm cut into
N equal, contiguous bins; equal flux per band, the magnitude of an N-band point shifted
by 2.5 log10(N / 2) so that the x axis is the magnitude at which the 2-band sensor gets
the same photons) and writes one figure (Strehl per N and detector; the paired R = 30 -
R = inf difference) and one CSV.

    python -m soapy_pwfs.analysis.og_nband_contiguous docs/figures \\
        1:runs/nb1 2:runs/nb2 3:runs/nb3 5:runs/nb5 single:runs/nbsingle
"""

from __future__ import annotations

import csv
import json
import math
import sys
from pathlib import Path

import numpy as np

from soapy_pwfs.analysis.og_figures import read_results

#: Largest mismatch [mag] tolerated between the shifted magnitude and the grid value
#: (the sweeps give the shift to 2 decimals).
_MAGNITUDE_TOLERANCE = 0.01


def read_points(sweep_dir: Path) -> list[dict]:
    """Every finished point of a sweep folder (``points/*.json``), whatever grid the
    last resumed call named; ``results.csv`` when there are no point files."""
    files = sorted((Path(sweep_dir) / "points").glob("*.json"))
    if not files:
        return read_results(sweep_dir)
    return [json.loads(f.read_text()) for f in files]


def equal_flux_shift(n_bands: int) -> float:
    """Per-band magnitude minus the 2-band-equivalent magnitude [mag] at equal total flux."""
    return 2.5 * math.log10(n_bands / 2)


def collect(sweeps: dict[str, list[Path]]) -> list[dict]:
    """One row per (sensor, variant, 2-band-equivalent magnitude, seed).

    ``sweeps`` maps "1", "2", "3", "5" (N bands) or "single" (one band alone at the
    flux of one band of the 2-band sensor, no shift) to sweep folders.
    """
    out = []
    for label, dirs in sweeps.items():
        shift = 0.0 if label == "single" else equal_flux_shift(int(label))
        rows = {r["point_id"]: r for d in dirs for r in read_points(d)}.values()
        for r in rows:
            mag = float(r["photometry.magnitude"]) - shift
            rounded = round(mag)
            if abs(mag - rounded) > _MAGNITUDE_TOLERANCE:
                raise ValueError(
                    f"{label} bands: magnitude {r['photometry.magnitude']} does not map to a "
                    f"whole 2-band-equivalent magnitude (shift {shift:.3f})"
                )
            out.append(
                {
                    "sensor": label,
                    "variant": r["variant"],
                    "magnitude": float(rounded),
                    "seed": int(r["seed"]),
                    "strehl": float(r["long_exposure_strehl"]),
                }
            )
    return out


def summarise(rows: list[dict]) -> list[dict]:
    """Mean, spread and count per (sensor, variant, magnitude), and the paired R = 30 -
    R = inf difference (same seeds) where both exist."""
    groups: dict[tuple, dict[int, float]] = {}
    for r in rows:
        groups.setdefault((r["sensor"], r["variant"], r["magnitude"]), {})[r["seed"]] = r["strehl"]
    out = []
    for (sensor, variant, mag), by_seed in sorted(groups.items()):
        values = np.array(list(by_seed.values()))
        entry = {
            "sensor": sensor,
            "variant": variant,
            "magnitude": mag,
            "n_atmospheres": values.size,
            "strehl_mean": float(values.mean()),
            "strehl_std": float(values.std(ddof=1)) if values.size > 1 else float("nan"),
            "r30_minus_rinf": float("nan"),
        }
        if variant == "combined-R30":
            ref = groups.get((sensor, "combined-Rinf", mag), {})
            paired = [by_seed[s] - ref[s] for s in by_seed if s in ref]
            if paired:
                entry["r30_minus_rinf"] = float(np.mean(paired))
        out.append(entry)
    return out


def write(summary: list[dict], out_dir: Path) -> list[Path]:
    """``og_nband_contiguous.csv`` and ``og_nband_contiguous.png`` in ``out_dir``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    table = out_dir / "og_nband_contiguous.csv"
    keys = list(summary[0])
    with open(table, "w", newline="") as handle:
        w = csv.DictWriter(handle, fieldnames=keys)
        w.writeheader()
        for e in summary:
            w.writerow({k: f"{v:.4f}" if isinstance(v, float) else v for k, v in e.items()})

    def series(sensor, variant, key="strehl_mean"):
        sel = [e for e in summary if e["sensor"] == sensor and e["variant"] == variant]
        return np.array([e["magnitude"] for e in sel]), np.array([e[key] for e in sel])

    fig, (ax, dax) = plt.subplots(1, 2, figsize=(11, 4), gridspec_kw={"width_ratios": [3, 2]})
    colours = {"1": "C0", "2": "C1", "3": "C2", "5": "C3"}
    for sensor, colour in colours.items():
        for variant, style, tag in (
            ("combined-Rinf", "-", "R = inf"),
            ("combined-R30", "--", "R = 30"),
        ):
            m, s = series(sensor, variant)
            if m.size:
                ax.plot(
                    m, s, style, marker="o", ms=4, color=colour, label=f"{sensor} band(s), {tag}"
                )
        m, d = series(sensor, "combined-R30", "r30_minus_rinf")
        if m.size:
            dax.plot(m, d, marker="o", ms=4, color=colour, label=f"{sensor} bands")
    for sensor in colours:
        m, s = series(sensor, "summed")
        if m.size:
            ax.plot(m, s, "k:", marker="s", ms=4, label=f"summed (CCD), {sensor} sub-bands")
    for variant, marker in (("single-725", "v"), ("single-1475", "^")):
        m, s = series("single", variant)
        if m.size:
            ax.plot(m, s, ":", color="grey", marker=marker, ms=4, label=f"{variant[7:]} nm alone")
    ax.set_xlabel("magnitude of the 2-band flux (equal total flux)")
    ax.set_ylabel("long-exposure Strehl at 1650 nm")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    dax.axhline(0.0, color="grey", lw=0.8)
    dax.set_xlabel("magnitude of the 2-band flux")
    dax.set_ylabel("Strehl, R = 30 minus R = inf (paired)")
    dax.grid(alpha=0.3)
    dax.legend(fontsize=7)
    fig.suptitle("350-1850 nm in N contiguous MKID bins, 160 phase px", fontsize=10)
    fig.tight_layout()
    png = out_dir / "og_nband_contiguous.png"
    fig.savefig(png, dpi=90)
    plt.close(fig)
    return [png, table]


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if len(args) < 2:
        print(__doc__)
        return 2
    sweeps: dict[str, list[Path]] = {}
    for item in args[1:]:
        label, _, dirs = item.partition(":")
        sweeps[label] = [Path(d) for d in dirs.split(",")]
    summary = summarise(collect(sweeps))
    for e in summary:
        print(
            f"{e['sensor']:>6} {e['variant']:<14} {e['magnitude']:5.1f} "
            f"n={e['n_atmospheres']} {e['strehl_mean']:.4f} +- {e['strehl_std']:.4f} "
            f"R30-Rinf {e['r30_minus_rinf']:+.4f}"
        )
    print(write(summary, Path(args[0])))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
