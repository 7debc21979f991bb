"""Figures of a sweep: Strehl against the first numeric grid axis, one curve per variant."""

from __future__ import annotations

import csv
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import yaml

from soapy_pwfs.experiments.sweep import MEAN_COLUMNS


def plot_sweep(out_dir: Path) -> list[Path]:
    """Plot ``results_mean.csv`` of a sweep folder; returns the figure paths."""
    table = out_dir / "results_mean.csv"
    if not table.exists():
        return []
    spec = yaml.safe_load((out_dir / "sweep.yaml").read_text())
    axes = list(spec.get("grid") or {})
    if not axes:
        return []
    x_key = axes[0]
    with open(table) as handle:
        rows = list(csv.DictReader(handle))
    curve_keys = [k for k in rows[0] if k != x_key and k not in MEAN_COLUMNS]
    curves: dict[str, list[tuple[float, float, float]]] = {}
    for row in rows:
        label = ", ".join(row[k] for k in curve_keys) or "all"
        curves.setdefault(label, []).append(
            (float(row[x_key]), float(row["strehl_mean"]), float(row["strehl_std"]))
        )
    fig, ax = plt.subplots(figsize=(7, 4.5))
    for label, values in sorted(curves.items()):
        values.sort()
        x, y, e = (np.array(v) for v in zip(*values, strict=True))
        ax.errorbar(x, y, yerr=e, marker="o", ms=4, capsize=3, label=label)
    ax.set_xlabel(x_key)
    ax.set_ylabel("long-exposure Strehl (mean over atmospheres)")
    ax.set_ylim(0, 1)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(f"{Path(spec['config']).name}: {len(spec['seeds'])} atmospheres per point")
    path = out_dir / f"strehl_vs_{x_key.replace('.', '_')}.png"
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return [path]
