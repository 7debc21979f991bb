"""The paper's sweep figures: Strehl against an x axis, one curve per variant.

A sweep figure's runs are one resumable sweep (:func:`~soapy_pwfs.experiments.sweep.run_sweep`)
whose variants are ``curve@x`` (:func:`~soapy_pwfs.experiments.paper_definition.sweep_variants`),
sharing runs with other figures through the store. :func:`sweep_table` reduces its
rows to the mean and spread over atmospheres of each (curve, x), plotted with the
points that do not have every atmosphere yet drawn hollow; :func:`finished_rows`
tabulates a running or interrupted campaign, and :func:`paper_sweep_points` lists
every run a figure needs (the cost of a campaign).
"""

from __future__ import annotations

import csv
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from soapy_pwfs.errors import ConfigError
from soapy_pwfs.experiments.paper_definition import (
    PLOT_AXES,
    PaperFigure,
    base_dict,
    sweep_variants,
)
from soapy_pwfs.experiments.sweep import run_sweep, seeds_of
from soapy_pwfs.experiments.sweep_grid import expand_grid
from soapy_pwfs.experiments.sweep_point import fingerprint, point_config
from soapy_pwfs.experiments.sweep_resume import finished_points
from soapy_pwfs.experiments.sweep_store import store_rows
from soapy_pwfs.experiments.sweep_tables import relabel
from soapy_pwfs.runtime.cache import atomic_write_text, atomic_writer

__all__ = ["finished_rows", "paper_sweep_points", "sweep_table"]

Report = Callable[[str], None]


def write_rows_csv(path: Path, rows: list[dict]) -> None:
    keys = list(dict.fromkeys(k for r in rows for k in r))
    with atomic_writer(path, "w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=keys)
        writer.writeheader()
        writer.writerows(rows)


def sweep_table(rows: list[dict]) -> list[dict]:
    """Mean and spread over seeds of each (curve, x) from sweep result rows."""
    groups: dict[tuple[str, float], list[dict]] = {}
    for row in rows:
        curve, _, x = str(row["variant"]).rpartition("@")
        groups.setdefault((curve, float(x)), []).append(row)
    table = []
    for (curve, x), members in sorted(groups.items()):
        s = np.array([m["long_exposure_strehl"] for m in members])
        photons = [float(p) for p in members[0]["photons_per_frame"]]
        halves = [m.get("long_exposure_strehl_halves") for m in members]
        half_diff = [abs(h[1] - h[0]) for h in halves if h]
        table.append(
            {
                "curve": curve,
                "x": x,
                "n_seeds": len(members),
                "strehl_mean": round(float(s.mean()), 5),
                "strehl_std": round(float(s.std()), 5),
                "strehl_min": round(float(s.min()), 5),
                "strehl_max": round(float(s.max()), 5),
                "residual_rms_nm": round(
                    float(np.mean([m["residual_rms_nm"] for m in members])), 2
                ),
                "residual_rms_nm_last10pct": round(
                    float(np.mean([m.get("residual_rms_nm_last10pct", np.nan) for m in members])),
                    2,
                ),
                "strehl_halves_absdiff_mean": (
                    round(float(np.mean(half_diff)), 5) if half_diff else ""
                ),
                "photons_per_frame_per_band": ";".join(f"{p:.4g}" for p in photons),
                "photons_per_frame_total": float(f"{sum(photons):.4g}"),
                "frames": members[0].get("frames"),
                "seconds_per_frame": round(
                    float(np.mean([m["seconds_per_frame"] for m in members])), 5
                ),
            }
        )
    return table


def _plot_sweep(fig: PaperFigure, table: list[dict], png: Path, profile: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    f, ax = plt.subplots(figsize=(6.4, 4.2))
    column = PLOT_AXES[fig.x_plot]
    n_full = max(r["n_seeds"] for r in table)
    for curve in dict.fromkeys(r["curve"] for r in table):
        rows = [r for r in table if r["curve"] == curve]
        x = np.array([r[column] for r in rows])
        y = np.array([r["strehl_mean"] for r in rows])
        lo = y - np.array([r["strehl_min"] for r in rows])
        hi = np.array([r["strehl_max"] for r in rows]) - y
        bars = ax.errorbar(x, y, yerr=[lo, hi], marker="o", ms=3, capsize=2, label=curve)
        # a campaign in progress: points that do not have every atmosphere yet, hollow
        partial = np.array([r["n_seeds"] < n_full for r in rows])
        if partial.any():
            ax.plot(x[partial], y[partial], "o", ms=6, mfc="white", color=bars[0].get_color())
    if fig.x_log:
        ax.set_xscale("log")
    ax.set_xlabel(fig.x_label)
    ax.set_ylabel("long-exposure Strehl at 1650 nm")
    ax.set_ylim(0, 1)
    ax.grid(alpha=0.3)
    frames = table[0]["frames"]
    hollow = "; hollow: fewer so far" if any(r["n_seeds"] < n_full for r in table) else ""
    ax.set_title(
        f"{fig.title}\n({profile} profile: {n_full} atmosphere(s), {frames} frames; "
        f"bars: range{hollow})",
        fontsize=9,
    )
    ax.legend(fontsize=7)
    f.tight_layout()
    f.savefig(png, dpi=90)
    plt.close(f)


def paper_sweep_points(fig: PaperFigure) -> dict[str, tuple[str, Any]]:
    """Every run of a sweep figure: fingerprint -> (curve, resolved configuration).

    Two definitions whose runs have the same fingerprint share them through the store
    (:func:`run_paper_figure`); this is how the cost of a campaign is counted.
    """
    base = base_dict(fig)
    points = expand_grid({}, sweep_variants(fig), seeds_of(base, fig.seeds))
    out = {}
    for point in points:
        config = point_config(base, point, fig.frames)
        curve = str(dict(point.labels)["variant"]).rpartition("@")[0]
        out[fingerprint(config)] = (curve, config)
    return out


def finished_rows(
    fig: PaperFigure, sweep_dir: Path, store: Path | None, report: Report | None = None
) -> list[dict]:
    """The finished runs of a sweep figure, from its folder or else the shared store.

    A damaged point or stored run is reported through ``report`` (by name, one line)
    and left out of the table, never tabulated silently.
    """
    report = report or (lambda line: None)
    base = base_dict(fig)
    points = expand_grid({}, sweep_variants(fig), seeds_of(base, fig.seeds))
    fate = "not tabulated: run the figure without --tables-only to recompute it"
    here = finished_points(sweep_dir, report, fate)
    shared = store_rows(store, report, fate) if store is not None else {}
    rows = []
    for point in points:
        fp = fingerprint(point_config(base, point, fig.frames))
        row = here.get(point.point_id)
        if row is not None and row.get("fingerprint") == fp:
            rows.append(row)
        elif fp in shared:
            rows.append(relabel(shared[fp], point))
    return rows


def run_paper_sweep(
    fig: PaperFigure,
    out: Path,
    profile: str,
    scheduler: str,
    report: Report,
    tables_only: bool = False,
    store: Path | None = None,
):

    if tables_only:
        # What the finished points of a running or interrupted sweep say so far.
        rows = finished_rows(fig, out / "sweep", store, report)
        if not rows:
            raise ConfigError(str(out), "no finished point yet: run the figure first")
        report(f"{len(rows)} finished runs of {len(sweep_variants(fig)) * fig.seeds}")
        table = sweep_table(rows)
        write_rows_csv(out / "table.csv", table)
        _plot_sweep(fig, table, out / "figure.png", profile)
        return [out / "table.csv", out / "figure.png"]
    base = out / "base.yaml"
    atomic_write_text(base, yaml.safe_dump(base_dict(fig), sort_keys=False))
    rows = run_sweep(
        base,
        {},
        seeds=fig.seeds,
        out_dir=out / "sweep",
        frames=fig.frames,
        variants=sweep_variants(fig),
        scheduler=scheduler,
        progress=report,
        store=store,
    )
    table = sweep_table(rows)
    write_rows_csv(out / "table.csv", table)
    _plot_sweep(fig, table, out / "figure.png", profile)
    return [out / "table.csv", out / "figure.png"]
