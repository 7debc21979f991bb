"""The paper's Strehl-vs-magnitude curves at the fixed gain and at tuned modal gains.

Reads two result stores (``results/paper/store``: one scalar gain 0.6;
``results/paper_tuned/store``: ``control.modal_gains: optimized``), pairs every tuned
run with the fixed-gain run of the same sensor, scheme, magnitude and atmosphere
(seed), and draws

- (a) long-exposure Strehl against magnitude, fixed (dashed, open) and tuned (solid,
  filled), mean and spread over atmospheres;
- (b) tuned minus fixed, each atmosphere a dot, the mean a line;
- (c) 1700 nm minus 500 nm alone, each atmosphere, at both tunings: where it crosses 0
  is the paper's band crossing.

Run::

    python -m soapy_pwfs.analysis.tuned_comparison results/paper/store \\
        results/paper_tuned/store docs/figures/paper/fixed_vs_tuned_full.png
"""

from __future__ import annotations

import argparse
import json
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np

#: The curves of the comparison: label -> (bands nm, control scheme).
CURVES = {
    "single-500": ((500.0,), "single"),
    "single-1700": ((1700.0,), "single"),
    "summed": ((500.0, 1700.0), "summed"),
    "combined": ((500.0, 1700.0), "combined"),
}

#: Modulation of the curves compared (the paper's default; figure 3 also has 0.16").
MODULATION_ARCSEC = 0.08


def _curve_of(config: dict[str, Any]) -> str | None:
    bands = tuple(float(w) for w in config["wfs"]["wavelengths_nm"])
    if abs(float(config["wfs"]["modulation_arcsec"]) - MODULATION_ARCSEC) > 1e-9:
        return None
    if config["control"].get("optical_gain_compensation", "none") not in (None, "none"):
        return None
    for name, (curve_bands, scheme) in CURVES.items():
        if bands == curve_bands and config["control"]["scheme"] == scheme:
            return name
    return None


def read_store(store: Path) -> dict[tuple[str, float, int], float]:
    """``{(curve, magnitude, seed): long-exposure Strehl}`` of a store's rows."""
    out = {}
    for path in sorted(Path(store).glob("*.json")):
        row = json.loads(path.read_text())
        config = row.get("config")
        if not config:
            continue
        curve = _curve_of(config)
        if curve is None:
            continue
        key = (curve, float(config["photometry"]["magnitude"]), int(row["seed"]))
        out[key] = float(row["long_exposure_strehl"])
    return out


def paired(
    fixed: dict[tuple[str, float, int], float], tuned: dict[tuple[str, float, int], float]
) -> dict[str, dict[float, list[tuple[float, float]]]]:
    """``{curve: {magnitude: [(fixed, tuned) per atmosphere]}}`` where both ran."""
    out: dict[str, dict[float, list[tuple[float, float]]]] = defaultdict(lambda: defaultdict(list))
    for key, value in sorted(tuned.items()):
        if key in fixed:
            curve, magnitude, _ = key
            out[curve][magnitude].append((fixed[key], value))
    return out


def band_difference(
    store: dict[tuple[str, float, int], float],
) -> dict[float, list[float]]:
    """``{magnitude: [S(1700) - S(500) per atmosphere]}`` where both bands ran."""
    out: dict[float, list[float]] = defaultdict(list)
    for (curve, magnitude, seed), value in sorted(store.items()):
        if curve == "single-1700" and ("single-500", magnitude, seed) in store:
            out[magnitude].append(value - store[("single-500", magnitude, seed)])
    return out


def plot(fixed_store: Path, tuned_store: Path, path: Path) -> Path:
    """Write the three-panel figure; returns its path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fixed, tuned = read_store(fixed_store), read_store(tuned_store)
    pairs = paired(fixed, tuned)
    fig, axes = plt.subplots(1, 3, figsize=(14.5, 4.4))
    colours = dict(zip(CURVES, ("tab:blue", "tab:red", "tab:green", "tab:purple"), strict=True))
    markers = dict(zip(CURVES, ("o", "s", "^", "D"), strict=True))
    for curve, by_mag in pairs.items():
        mags = np.array(sorted(by_mag))
        values = [np.array(by_mag[m]) for m in mags]
        for column, style, fill, label in ((0, "--", "none", "fixed 0.6"), (1, "-", None, "tuned")):
            mean = np.array([v[:, column].mean() for v in values])
            spread = np.array([v[:, column].std() for v in values])
            axes[0].errorbar(
                mags,
                mean,
                yerr=spread,
                ls=style,
                marker=markers[curve],
                ms=5,
                mfc=fill if fill else colours[curve],
                color=colours[curve],
                capsize=3,
                label=f"{curve}, {label}",
            )
        for m, v in zip(mags, values, strict=True):
            axes[1].plot(
                np.full(len(v), m),
                v[:, 1] - v[:, 0],
                markers[curve],
                color=colours[curve],
                ms=3,
                alpha=0.6,
            )
        axes[1].plot(
            mags,
            [float(np.mean(v[:, 1] - v[:, 0])) for v in values],
            "-",
            marker=markers[curve],
            color=colours[curve],
            label=curve,
        )
    for store, style, label in ((fixed, "--", "fixed 0.6"), (tuned, "-", "tuned")):
        diff = band_difference(store)
        mags = np.array(sorted(diff))
        if not len(mags):
            continue
        for m in mags:
            axes[2].plot(np.full(len(diff[m]), m), diff[m], "k.", ms=3, alpha=0.5)
        axes[2].plot(
            mags,
            [np.mean(diff[m]) for m in mags],
            "k" + style,
            marker="o",
            mfc="none" if style == "--" else "k",
            label=label,
        )
    axes[2].axhline(0.0, color="0.5", lw=0.8)
    axes[0].set_ylabel("long-exposure Strehl at 1650 nm")
    axes[0].set_title("(a) fixed gain 0.6 (dashed) and tuned (solid)", fontsize=9)
    axes[1].set_ylabel("tuned - fixed (same atmosphere)")
    axes[1].set_title("(b) what tuning buys, per atmosphere", fontsize=9)
    axes[2].set_ylabel("S(1700 nm alone) - S(500 nm alone)")
    axes[2].set_title("(c) the band crossing: below 0, 500 nm is better", fontsize=9)
    for ax in axes:
        ax.set_xlabel("guide star magnitude (V)")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=6, ncol=2)
    axes[1].legend(fontsize=7)
    axes[2].legend(fontsize=7)
    fig.suptitle(
        "The paper's curves at one scalar gain and at optimised modal gains "
        "(full profile: 4 atmospheres, 1000 frames, 160 phase px)",
        fontsize=10,
    )
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("fixed_store", type=Path)
    parser.add_argument("tuned_store", type=Path)
    parser.add_argument("figure", type=Path)
    args = parser.parse_args(argv)
    print(f"wrote {plot(args.fixed_store, args.tuned_store, args.figure)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
