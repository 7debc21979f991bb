"""The detector trade's tables and figure: equal-noise magnitude shifts from the rows.

The rows come from :mod:`soapy_pwfs.experiments.detector_trade` (one per layout, star
and magnitude); this module only reads them: the magnitude at which a layout's noise
equals the reference's, with its interpolation uncertainty, as tables, a figure and
the files of record (``trade_noise.*``).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from soapy_pwfs.experiments.detector_trade import TradeStudy
from soapy_pwfs.experiments.records import row_checksum, row_text
from soapy_pwfs.runtime.cache import atomic_write_text, atomic_writer


def equal_noise_magnitude(
    magnitudes: Sequence[float],
    noise: Sequence[float],
    target: float,
    method: str = "linear",
) -> float:
    """Magnitude at which a noise-vs-magnitude curve reaches ``target`` (NaN outside
    the table's magnitudes).

    ``method`` "linear": log-linear between neighbouring magnitudes; "pchip": a
    monotone cubic through log noise (scipy's PCHIP), which follows the curve's bend.
    The brightest crossing is returned. The two agree on a photon-limited curve
    (straight in log noise); where they differ, the difference is the interpolation's
    uncertainty (:func:`shift_table` reports it).
    """
    m = np.asarray(magnitudes, dtype=float)
    log_noise = np.log(np.asarray(noise, dtype=float))
    order = np.argsort(m)
    m, log_noise = m[order], log_noise[order]
    t = math.log(target)
    if method not in ("linear", "pchip"):
        raise ValueError(f"method must be 'linear' or 'pchip' (got {method!r})")
    curve = None
    if method == "pchip" and len(m) > 2:
        from scipy.interpolate import PchipInterpolator

        curve = PchipInterpolator(m, log_noise)
    for i in range(len(m) - 1):
        lo, hi = log_noise[i], log_noise[i + 1]
        if (lo - t) * (hi - t) <= 0 and lo != hi:
            linear = float(m[i] + (m[i + 1] - m[i]) * (t - lo) / (hi - lo))
            if curve is None or t in (lo, hi):
                return linear
            from scipy.optimize import brentq

            # PCHIP keeps each interval monotone where the data are, so the root is one
            return float(brentq(lambda x: float(curve(x)) - t, m[i], m[i + 1], xtol=1e-9))
    return float("nan")


def _curves(rows: Sequence[Mapping[str, Any]]) -> dict[tuple[str, str], dict[float, float]]:
    curves: dict[tuple[str, str], dict[float, float]] = {}
    for row in rows:
        curves.setdefault((row["variant"], row["star"]), {})[row["magnitude"]] = row["noise_nm2"]
    return curves


def shift_table(
    rows: Sequence[Mapping[str, Any]],
    study: TradeStudy,
    method: str = "linear",
    reference: str | None = None,
) -> dict[tuple[str, str], dict[float, float]]:
    """(variant, star) -> {reference magnitude: magnitude shift at equal noise}.

    The shift is ``m_variant - m_ref`` where ``m_variant`` is the magnitude at which the
    variant's noise equals the reference layout's noise at ``m_ref`` (same star):
    positive = the variant reaches the same noise on a fainter star. ``method``: the
    interpolation of :func:`equal_noise_magnitude`; ``reference``: a layout or joint
    label (default the study's ``reference``).
    """
    curves = _curves(rows)
    out = {}
    for (variant, star), curve in curves.items():
        ref = curves.get((reference or study.reference, star))
        if ref is None:
            continue
        mags = sorted(curve)
        shifts = {}
        for m_ref in study.reference_magnitudes:
            if m_ref not in ref:
                shifts[m_ref] = float("nan")
                continue
            m = equal_noise_magnitude(mags, [curve[k] for k in mags], ref[m_ref], method)
            shifts[m_ref] = m - m_ref
        out[(variant, star)] = shifts
    return out


def shift_uncertainty_table(
    rows: Sequence[Mapping[str, Any]], study: TradeStudy, reference: str | None = None
) -> dict[tuple[str, str], dict[float, float]]:
    """(variant, star) -> {reference magnitude: |log-linear - PCHIP| shift}: how much
    the tabulated shift depends on interpolating between the table's magnitudes."""
    linear = shift_table(rows, study, reference=reference)
    cubic = shift_table(rows, study, "pchip", reference)
    return {
        key: {m: abs(value - cubic[key][m]) for m, value in shifts.items()}
        for key, shifts in linear.items()
    }


def format_shift_table(
    rows: Sequence[Mapping[str, Any]], study: TradeStudy, reference: str | None = None
) -> list[str]:
    """Markdown: equal-noise magnitude shifts against ``reference`` (default the
    study's), each with its interpolation uncertainty. A shift the table's magnitudes
    cannot give says why: the layout's noise never falls that low (a dead-time MKID's
    floor at the bright end), or it needs a star fainter than the table's faintest."""
    reference = reference or study.reference
    table = shift_table(rows, study, reference=reference)
    spread = shift_uncertainty_table(rows, study, reference)
    curves = _curves(rows)
    refs = study.reference_magnitudes
    lines = [
        f"Magnitude shift at equal modal noise against `{reference}` (positive: "
        "the layout reaches the reference's noise on a fainter star); +- the difference "
        "between log-linear and monotone-cubic interpolation between the table's "
        "magnitudes (the rows themselves are deterministic given the pixel maps):",
        "",
        "| layout | star | " + " | ".join(f"at ref. mag {m:g}" for m in refs) + " |",
        "|" + "---|" * (2 + len(refs)),
    ]
    for (variant, star), shifts in table.items():
        cells = []
        for m in refs:
            if not math.isnan(shifts[m]):
                cells.append(f"{shifts[m]:+.2f} +- {spread[(variant, star)][m]:.2f}")
                continue
            own, target = curves[(variant, star)], curves[(reference, star)].get(m)
            if target is not None and target < min(own.values()):
                cells.append(f"never (floor {min(own.values()):.3g} nm^2)")
            else:
                cells.append("beyond the table")
        lines.append(f"| {variant} | {star} | {' | '.join(cells)} |")
    return lines


def trade_figure(rows: Sequence[Mapping[str, Any]], study: TradeStudy, path: Path) -> Path:
    """Modal noise against magnitude, one panel per star, one curve per layout."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    stars = list(study.stars)
    fig, axes = plt.subplots(1, len(stars), figsize=(5.2 * len(stars), 4.2), squeeze=False)
    for ax, star in zip(axes[0], stars, strict=True):
        variants = sorted({r["variant"] for r in rows if r["star"] == star})
        for variant in variants:
            pts = sorted(
                (r["magnitude"], r["noise_nm2"])
                for r in rows
                if r["star"] == star and r["variant"] == variant
            )
            style = "k-o" if variant == study.reference else ("--s" if "+" in variant else "-o")
            ax.semilogy(*zip(*pts, strict=True), style, ms=3.5, label=variant)
        ax.set_title(f"{star} star")
        ax.set_xlabel("guide-star magnitude")
        ax.set_ylabel("modal noise variance, summed over modes [nm$^2$]")
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=7)
    fig.suptitle("Pyramid WFS noise through each layout's own weighted reconstructor")
    fig.tight_layout()
    save_figure(fig, path)
    plt.close(fig)
    return path


def save_figure(fig, path: Path) -> None:
    """Write a figure whole (a stopped write leaves the previous file or none)."""

    with atomic_writer(path) as handle:
        fig.savefig(handle, format=path.suffix.lstrip(".") or "png", dpi=120)


def write_trade_tables(
    rows: Sequence[Mapping[str, Any]], study: TradeStudy, out_dir: Path
) -> list[Path]:
    """``trade_noise.csv / .json / .md / .png``, each stamped with the checksum of the
    rows it was made from (files of different runs tell themselves apart), every file
    written atomically."""

    stamp = row_checksum({"rows": list(rows)})[:16]
    keys = ["variant", "star", "magnitude", "noise_nm2", "detected_counts"]
    csv = out_dir / "trade_noise.csv"
    atomic_write_text(
        csv,
        f"# rows {stamp}\n"
        + ",".join(keys)
        + "\n"
        + "".join(",".join(str(r.get(k, "")) for k in keys) + "\n" for r in rows),
    )
    shifts = {
        f"{variant}|{star}": {f"{m:g}": v for m, v in s.items()}
        for (variant, star), s in shift_table(rows, study).items()
    }
    spread = {
        f"{variant}|{star}": {f"{m:g}": v for m, v in s.items()}
        for (variant, star), s in shift_uncertainty_table(rows, study).items()
    }
    against = {
        label: {
            f"{variant}|{star}": {f"{m:g}": v for m, v in s.items()}
            for (variant, star), s in shift_table(rows, study, reference=label).items()
        }
        for label in study.compare_with
    }
    js = out_dir / "trade_noise.json"
    atomic_write_text(
        js,
        row_text(
            {
                "rows_stamp": stamp,
                "rows": list(rows),
                "shifts": shifts,
                "shift_interpolation_uncertainty": spread,
                "shifts_against": against,
            }
        ),
    )
    md = out_dir / "trade_noise.md"
    tables = format_shift_table(rows, study)
    for label in study.compare_with:
        tables += ["", *format_shift_table(rows, study, label)]
    atomic_write_text(md, "\n".join([*tables, "", f"rows {stamp}"]) + "\n")
    return [csv, js, md, trade_figure(rows, study, out_dir / "trade_noise.png")]
