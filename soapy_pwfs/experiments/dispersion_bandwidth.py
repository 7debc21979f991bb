"""Strehl versus sensing bandwidth behind a dispersive pyramid: CCD versus MKID.

Each sensing band of fractional width ``f`` around ``centre_nm`` is simulated as
``n_sub`` contiguous sub-bands, each with its own chromatic pupil offset (the
``dispersion`` section of the base configuration) and its share of a zero-colour star's
flux. Detectors:

- ``ccd``: sums every sub-band into one image, calibrated on that summed image;
- ``mkid_R<R>``: an MKID of resolving power R (band confusion from
  :func:`soapy_pwfs.detectors.band_confusion.band_confusion_matrix` between sub-bands) whose
  energy bins hold ``K`` sub-bands each, ``K`` the divisor of ``n_sub`` closest to
  ``f R`` (bins about one resolution element wide); every bin has its own slopes,
  reference and interaction matrix (the ``combined`` scheme);
- ``ccd_achromatic``: the CCD behind an ideal achromatic prism (reference).

The grid runs through :func:`soapy_pwfs.experiments.sweep.run_sweep` (resumable). Run::

    python -m soapy_pwfs.experiments.dispersion_bandwidth conf/dispersion_loop.yaml \\
        --out runs/dispersion_bandwidth
"""

from __future__ import annotations

import argparse
import csv
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import yaml

DEFAULT_FRACTIONS = (0.1, 0.2, 0.4, 0.6)
DEFAULT_RESOLVING_POWERS = (10.0, 30.0, 50.0)


def sub_bands(centre_nm: float, fraction: float, n_sub: int) -> tuple[list[float], float]:
    """Centres and common width (nm) of ``n_sub`` contiguous sub-bands across the band."""
    width = fraction * centre_nm
    step = width / n_sub
    lo = centre_nm - width / 2
    return [round(lo + (k + 0.5) * step, 6) for k in range(n_sub)], step


def measured_bins(fraction: float, resolving_power: float, n_sub: int) -> int:
    """Energy bins: the divisor of n_sub closest to f R (ties to the coarser), at least 1."""
    target = fraction * resolving_power
    divisors = [d for d in range(1, n_sub + 1) if n_sub % d == 0]
    return min(divisors, key=lambda d: (abs(d - target), d))


def variants(
    centre_nm: float,
    fractions: Sequence[float],
    resolving_powers: Sequence[float],
    n_sub: int,
) -> dict[str, dict[str, Any]]:
    """Named override sets: one per (detector, bandwidth)."""
    out: dict[str, dict[str, Any]] = {}
    for f in fractions:
        waves, width = sub_bands(centre_nm, f, n_sub)
        common = {"wfs.wavelengths_nm": waves, "wfs.bandwidths_nm": [width]}
        tag = f"{100 * f:g}%"
        out[f"ccd|{tag}"] = common | {"detector.type": "ccd", "control.scheme": "summed"}
        out[f"ccd_achromatic|{tag}"] = common | {
            "detector.type": "ccd",
            "control.scheme": "summed",
            "dispersion.enabled": False,
        }
        for r in resolving_powers:
            out[f"mkid_R{r:g}|{tag}"] = common | {
                "detector.type": "mkid",
                "detector.resolving_power": float(r),
                "detector.reference_wavelength_nm": centre_nm,
                "dispersion.measured_bands": measured_bins(f, r, n_sub),
                "control.scheme": "combined",
            }
    return out


def summarise(rows: list[dict], base: dict, centre_nm: float, n_sub: int) -> list[dict]:
    """Mean over seeds per (detector, bandwidth, magnitude), with the band's offsets."""
    from soapy_pwfs.config import config_from_dict
    from soapy_pwfs.families.prism import band_pupil_offsets

    groups: dict[tuple, list[dict]] = {}
    for row in rows:
        detector, tag = row["variant"].split("|")
        key = (detector, float(tag.rstrip("%")) / 100, float(row["photometry.magnitude"]))
        groups.setdefault(key, []).append(row)
    table = []
    for (detector, fraction, magnitude), members in sorted(groups.items()):
        waves, width = sub_bands(centre_nm, fraction, n_sub)
        data = yaml.safe_load(yaml.safe_dump(base))
        data.setdefault("wfs", {}).update(wavelengths_nm=waves, bandwidths_nm=[width])
        offsets = band_pupil_offsets(config_from_dict(data))
        strehl = np.array([m["long_exposure_strehl"] for m in members])
        rms = np.array([m["residual_rms_nm"] for m in members])
        overrides = members[0]["overrides"]
        table.append(
            {
                "detector": detector,
                "bandwidth_fraction": fraction,
                "bandwidth_nm": round(fraction * centre_nm, 3),
                "magnitude": magnitude,
                "measured_bands": overrides.get(
                    "dispersion.measured_bands", 1 if detector.startswith("ccd") else n_sub
                ),
                "max_abs_pupil_offset_px": 0.0
                if detector == "ccd_achromatic"
                else round(float(np.max(np.abs(offsets))), 4),
                "photons_per_frame": round(float(np.sum(members[0]["photons_per_frame"])), 1),
                "long_exposure_strehl": round(float(strehl.mean()), 4),
                "strehl_std": round(float(strehl.std()), 4),
                "residual_rms_nm": round(float(rms.mean()), 2),
                "seeds": len(members),
            }
        )
    return table


def plot(table: list[dict], path: Path, centre_nm: float) -> None:
    """Strehl vs bandwidth, one panel per magnitude, one line per detector."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    magnitudes = sorted({r["magnitude"] for r in table})
    detectors = sorted({r["detector"] for r in table}, key=lambda d: (d != "ccd_achromatic", d))
    fig, axes = plt.subplots(
        1, len(magnitudes), figsize=(4.6 * len(magnitudes), 3.8), squeeze=False
    )
    styles = {"ccd": ("k", "o", "-"), "ccd_achromatic": ("0.6", "", "--")}
    for ax, mag in zip(axes[0], magnitudes, strict=True):
        for i, det in enumerate(detectors):
            rows = sorted(
                (r for r in table if r["detector"] == det and r["magnitude"] == mag),
                key=lambda r: r["bandwidth_fraction"],
            )
            colour, marker, line = styles.get(det, (f"C{i}", "s", "-"))
            ax.errorbar(
                [100 * r["bandwidth_fraction"] for r in rows],
                [r["long_exposure_strehl"] for r in rows],
                yerr=[r["strehl_std"] for r in rows] if rows and rows[0]["seeds"] > 1 else None,
                color=colour,
                marker=marker,
                ls=line,
                ms=4,
                label={"ccd": "CCD (summed)", "ccd_achromatic": "CCD, achromatic prism"}.get(
                    det, det.replace("mkid_R", "MKID R=")
                ),
            )
        top = ax.twiny()
        top.set_xlim(ax.get_xlim())
        fractions = sorted({r["bandwidth_fraction"] for r in table})
        offsets = {
            r["bandwidth_fraction"]: r["max_abs_pupil_offset_px"]
            for r in table
            if r["detector"] == "ccd"
        }
        top.set_xticks([100 * f for f in fractions])
        top.set_xticklabels([f"{offsets.get(f, 0):.2f}" for f in fractions], fontsize=7)
        top.set_xlabel("max |pupil offset| in the band (px)", fontsize=8)
        ax.set_xlabel(f"sensing bandwidth (% of {centre_nm:g} nm)")
        ax.set_ylabel("long-exposure Strehl (1.65 µm)")
        ax.set_title(f"magnitude {mag:g}", fontsize=9)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    """Command-line entry: run (or resume) the grid, write CSV and PNG."""
    from soapy_pwfs.errors import ConfigError, ParameterError
    from soapy_pwfs.experiments.sweep import run_sweep

    parser = argparse.ArgumentParser(
        prog="python -m soapy_pwfs.experiments.dispersion_bandwidth", description=__doc__
    )
    parser.add_argument("config", help="base YAML (conf/dispersion_loop.yaml)")
    parser.add_argument("--out", default="runs/dispersion_bandwidth")
    parser.add_argument("--centre-nm", type=float, default=600.0)
    parser.add_argument("--fractions", type=float, nargs="+", default=list(DEFAULT_FRACTIONS))
    parser.add_argument("--R", type=float, nargs="+", default=list(DEFAULT_RESOLVING_POWERS))
    parser.add_argument("--sub-bands", type=int, default=4)
    parser.add_argument("--magnitudes", type=float, nargs="+", default=[8.0, 13.0])
    parser.add_argument("--seeds", type=int, default=1)
    parser.add_argument("--frames", type=int, default=None)
    args = parser.parse_args(argv)
    try:
        base = yaml.safe_load(Path(args.config).read_text()) or {}
        grid = {"photometry.magnitude": args.magnitudes}
        named = variants(args.centre_nm, args.fractions, args.R, args.sub_bands)
        rows = run_sweep(
            args.config,
            grid,
            seeds=args.seeds,
            out_dir=args.out,
            frames=args.frames,
            variants=named,
            progress=lambda line: print(line, file=sys.stderr, flush=True),
        )
    except (ConfigError, ParameterError) as exc:
        print(f"dispersion_bandwidth: configuration error: {exc}", file=sys.stderr)
        return 2
    table = summarise(rows, base, args.centre_nm, args.sub_bands)
    out = Path(args.out)
    path = out / "strehl_vs_bandwidth.csv"
    with open(path, "w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=list(table[0]))
        writer.writeheader()
        writer.writerows(table)
    plot(table, out / "strehl_vs_bandwidth.png", args.centre_nm)
    print(f"wrote {path} and {out / 'strehl_vs_bandwidth.png'}")
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
