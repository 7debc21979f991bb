"""The detector trade's closed loops (issue 29): the magnitude at which each layout
reaches a Strehl, with paired error bars.

The study's ``loops`` section names the layouts (variant labels of the noise table,
``mkid@mkid_today`` and the like), stars, magnitudes, seeds, frames and the controller
(dotted overrides, e.g. ``control.modal_gains: optimized`` with
``control.optical_gain_probe: dither``, a controller a telescope can run). The loops
run through :func:`soapy_pwfs.experiments.sweep.run_sweep` (resumable, a point sealed
as it finishes), one sweep variant per layout and star. For every layout, star and
seed the Strehl-vs-magnitude curve gives the magnitude at each Strehl level (linear
between the loops' magnitudes); the table gives the mean over seeds with its standard
error, and the difference from the reference layout paired seed by seed (the same
atmospheres and noise draws), whose scatter is the comparison's error bar. Joint
layouts (two pyramids) are not run: the loop has one sensor.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from soapy_pwfs.errors import ConfigError
from soapy_pwfs.experiments.detector_trade import Report, TradeStudy, layout_variants
from soapy_pwfs.experiments.trade_tables import save_figure

#: Keys of a study's ``loops`` section.
LOOP_KEYS = {"layouts", "stars", "magnitudes", "seeds", "frames", "set", "levels"}
#: Strehl levels the table reads by default (issue 29).
DEFAULT_LEVELS = (0.8, 0.5)


def check_loops(study: TradeStudy) -> dict[str, Any]:
    """The study's ``loops`` section, checked (a one-line error naming the key)."""
    loops = dict(study.loops or {})
    if not loops:
        raise ConfigError("loops", "the study has no loops section (docs/detector_trade.md)")
    unknown = sorted(set(loops) - LOOP_KEYS)
    if unknown:
        raise ConfigError(
            f"loops.{unknown[0]}", f"is not a loops key; they are {sorted(LOOP_KEYS)}"
        )
    variants = layout_variants(study)
    layouts = [str(v) for v in loops.get("layouts") or []]
    missing = [v for v in layouts if v not in variants]
    if not layouts or missing:
        raise ConfigError(
            "loops.layouts", f"names layout variants of the study {list(variants)} (got {missing})"
        )
    stars = [str(s) for s in loops.get("stars") or list(study.stars)]
    if any(s not in study.stars for s in stars):
        raise ConfigError("loops.stars", f"must be stars of the study {list(study.stars)}")
    magnitudes = sorted(float(m) for m in loops.get("magnitudes") or [])
    if len(magnitudes) < 2:
        raise ConfigError("loops.magnitudes", "needs two magnitudes or more to read a crossing")
    seeds = int(loops.get("seeds", 2))
    if seeds < 2:
        raise ConfigError("loops.seeds", "needs >= 2 paired atmospheres for an error bar")
    levels = [float(s) for s in loops.get("levels") or DEFAULT_LEVELS]
    if any(not 0.0 < s < 1.0 for s in levels):
        raise ConfigError("loops.levels", f"Strehl levels lie in (0, 1) (got {levels})")
    reference = study.reference if study.reference in layouts else layouts[0]
    return {
        "layouts": layouts,
        "stars": stars,
        "magnitudes": magnitudes,
        "seeds": seeds,
        "frames": loops.get("frames"),
        "set": dict(loops.get("set") or {}),
        "levels": levels,
        "reference": reference,
    }


def loop_label(variant: str, star: str) -> str:
    """Sweep variant label of one layout and star."""
    return f"{variant} {star}"


def loop_variants(study: TradeStudy) -> dict[str, dict[str, Any]]:
    """Sweep variant label -> the overrides that make the base that layout, star and
    controller (the detector section replaced whole, as in the noise table)."""
    loops = check_loops(study)
    variants = layout_variants(study)
    out = {}
    for star in loops["stars"]:
        for variant in loops["layouts"]:
            layout = variants[variant]
            overrides: dict[str, Any] = dict(study.stars[star])
            if layout["detector"]:
                overrides["detector"] = dict(layout["detector"])
            overrides.update(layout["set"])
            overrides.update(loops["set"])
            out[loop_label(variant, star)] = overrides
    return out


def run_trade_loops(
    study: TradeStudy,
    out_dir: Path,
    report: Report | None = None,
    scheduler: str = "serial",
) -> list[dict]:
    """Run (or resume) the study's closed loops in ``out_dir`` (a sweep folder)."""
    from soapy_pwfs.experiments.sweep import run_sweep

    loops = check_loops(study)
    return run_sweep(
        study.base,
        {"photometry.magnitude": loops["magnitudes"]},
        seeds=loops["seeds"],
        out_dir=out_dir,
        frames=loops["frames"],
        variants=loop_variants(study),
        progress=report,
        overrides=study.overrides,
        scheduler=scheduler,
    )


def magnitude_at_strehl(magnitudes: Sequence[float], strehl: Sequence[float], level: float):
    """Faintest magnitude at which a Strehl-vs-magnitude curve is still at ``level``
    (linear between the loops' magnitudes; NaN when it never crosses inside them)."""
    m = np.asarray(magnitudes, dtype=float)
    s = np.asarray(strehl, dtype=float)
    order = np.argsort(m)
    m, s = m[order], s[order]
    for i in range(len(m) - 2, -1, -1):  # the faint end first: the last crossing
        lo, hi = s[i], s[i + 1]
        if (lo - level) * (hi - level) <= 0 and lo != hi:
            return float(m[i] + (m[i + 1] - m[i]) * (lo - level) / (lo - hi))
    return float("nan")


def crossing_table(
    rows: Sequence[Mapping[str, Any]], study: TradeStudy
) -> dict[tuple[str, str], dict[float, dict[str, float]]]:
    """(layout, star) -> {level: {"mean", "sem", "paired", "paired_sem", "seeds"}}.

    ``mean`` +- ``sem``: the magnitude at the level over the seeds; ``paired`` +-
    ``paired_sem``: its difference from the reference layout's, seed by seed (positive:
    the layout holds the level on a fainter star).
    """
    loops = check_loops(study)
    curves: dict[tuple[str, str, int], dict[float, float]] = {}
    for row in rows:
        variant, _, star = str(row["variant"]).rpartition(" ")
        key = (variant, star, int(row["seed"]))
        curves.setdefault(key, {})[float(row["photometry.magnitude"])] = float(
            row["long_exposure_strehl"]
        )
    crossings: dict[tuple[str, str], dict[float, dict[int, float]]] = {}
    for (variant, star, seed), curve in curves.items():
        mags = sorted(curve)
        for level in loops["levels"]:
            value = magnitude_at_strehl(mags, [curve[m] for m in mags], level)
            crossings.setdefault((variant, star), {}).setdefault(level, {})[seed] = value
    out: dict[tuple[str, str], dict[float, dict[str, float]]] = {}
    for (variant, star), by_level in crossings.items():
        reference = crossings.get((loops["reference"], star), {})
        out[(variant, star)] = {}
        for level, by_seed in by_level.items():
            values = np.array(list(by_seed.values()))
            paired = np.array(
                [v - reference.get(level, {}).get(seed, math.nan) for seed, v in by_seed.items()]
            )
            out[(variant, star)][level] = {
                "mean": float(np.mean(values)),
                "sem": _sem(values),
                "paired": float(np.mean(paired)),
                "paired_sem": _sem(paired),
                "seeds": len(values),
            }
    return out


def _sem(values: np.ndarray) -> float:
    return float(np.std(values, ddof=1) / math.sqrt(len(values))) if len(values) > 1 else math.nan


def format_crossing_table(rows: Sequence[Mapping[str, Any]], study: TradeStudy) -> list[str]:
    """Markdown: magnitude at each Strehl level per layout and star, paired differences."""
    loops = check_loops(study)
    table = crossing_table(rows, study)
    levels = loops["levels"]
    controller = ", ".join(f"{k}: {v}" for k, v in loops["set"].items()) or "the base's"
    lines = [
        f"Closed loops ({controller}; {loops['seeds']} paired atmospheres): magnitude at "
        f"which the long-exposure Strehl is still at each level, mean +- standard error "
        f"over the seeds, and the difference from `{loops['reference']}` paired seed by "
        "seed (positive: a fainter star). n/a: the curve does not cross the level inside "
        "the loops' magnitudes.",
        "",
        "| layout | star | "
        + " | ".join(f"mag @ S={s:g} | vs ref. @ S={s:g}" for s in levels)
        + " |",
        "|" + "---|" * (2 + 2 * len(levels)),
    ]
    for (variant, star), by_level in table.items():
        cells = []
        for level in levels:
            c = by_level.get(level)
            if c is None or math.isnan(c["mean"]):
                cells += ["n/a", "n/a"]
                continue
            cells.append(f"{c['mean']:.2f} +- {c['sem']:.2f}")
            cells.append(
                "n/a" if math.isnan(c["paired"]) else f"{c['paired']:+.2f} +- {c['paired_sem']:.2f}"
            )
        lines.append(f"| {variant} | {star} | " + " | ".join(cells) + " |")
    return lines


def loop_figure(rows: Sequence[Mapping[str, Any]], study: TradeStudy, path: Path) -> Path:
    """Strehl against magnitude per layout (mean +- standard error over the seeds), one
    panel per star, the levels marked."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    loops = check_loops(study)
    stars = loops["stars"]
    fig, axes = plt.subplots(1, len(stars), figsize=(5.4 * len(stars), 4.2), squeeze=False)
    for ax, star in zip(axes[0], stars, strict=True):
        for variant in loops["layouts"]:
            label = loop_label(variant, star)
            by_mag: dict[float, list[float]] = {}
            for row in rows:
                if row["variant"] == label:
                    mag = float(row["photometry.magnitude"])
                    by_mag.setdefault(mag, []).append(float(row["long_exposure_strehl"]))
            if not by_mag:
                continue
            mags = sorted(by_mag)
            mean = [np.mean(by_mag[m]) for m in mags]
            err = [_sem(np.array(by_mag[m])) if len(by_mag[m]) > 1 else 0.0 for m in mags]
            ax.errorbar(mags, mean, yerr=err, marker="o", ms=3.5, capsize=3, label=variant)
        for level in loops["levels"]:
            ax.axhline(level, color="grey", ls=":", lw=0.8)
        ax.set_title(f"{star} star")
        ax.set_xlabel("guide-star magnitude")
        ax.set_ylabel("long-exposure Strehl at the science wavelength")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    fig.suptitle("Detector trade: closed loops, each layout with its own reconstructor")
    fig.tight_layout()
    save_figure(fig, path)
    plt.close(fig)
    return path


def read_loop_rows(sweep_dir: Path) -> list[dict[str, Any]]:
    """The finished loops of a sweep folder (its ``results.csv``)."""
    import csv

    path = Path(sweep_dir) / "results.csv"
    if not path.exists():
        raise ConfigError("--tables-only", f"no finished loops in {sweep_dir} (no results.csv)")
    with path.open(newline="") as handle:
        return list(csv.DictReader(handle))


def write_loop_tables(
    rows: Sequence[Mapping[str, Any]], study: TradeStudy, out_dir: Path
) -> list[Path]:
    """``trade_loops.md`` / ``.json`` / ``.png`` in ``out_dir``, each written whole."""
    import json

    from soapy_pwfs.runtime.cache import atomic_write_text

    table = crossing_table(rows, study)
    md = out_dir / "trade_loops.md"
    atomic_write_text(md, "\n".join(format_crossing_table(rows, study)) + "\n")
    js = out_dir / "trade_loops.json"
    atomic_write_text(
        js,
        json.dumps(
            {
                f"{variant}|{star}": {f"{level:g}": cell for level, cell in levels.items()}
                for (variant, star), levels in table.items()
            },
            indent=1,
        ),
    )
    return [md, js, loop_figure(rows, study, out_dir / "trade_loops.png")]
