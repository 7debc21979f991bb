"""The paper's claims beside our numbers, from the tables of ``soapy_pwfs paper`` runs.

    python benchmarks/paper_claims.py runs/paper --profile quick

Reads ``<root>/<figure>/<profile>/table.csv`` of figures 3-6 and prints a markdown table
(claim, paper, ours, verdict). Magnitude offsets are read where each curve crosses a
Strehl level: ``--level`` (default 0.9: a 10 % loss) times the best bright-star (first
magnitude) Strehl of the two single bands (linear interpolation in magnitude; a lower
bound if a curve is still above the level at the faintest magnitude).
"""

from __future__ import annotations

import argparse
import csv
import sys
from pathlib import Path

import numpy as np

#: Tolerances of the verdicts, printed beside each one.
PLATEAU_LOSS = 0.03  # Strehl lost by mag 11 that still reads "flat"
DROP = 0.05  # Strehl lost at the faintest magnitude that reads "falls"
BAND_CHOICE_MAG = (0.2, 1.0)  # magnitudes of "~0.5 mag"
COMBINING_MAG = (0.5, 1.5)  # magnitudes of "~1 mag"
EQUAL_PHOTONS = 0.03  # Strehl below the best band that still reads "at the level of"
BOTH_ENDS = 0.005  # Strehl below the best band that still reads "better" (atmosphere spread)
OG_TOLERANCE = 0.15  # |fitted optical gain - the paper's|
FIG6_SINGLE_BANDS = {"single-500": "500nm 0.08as", "single-1700": "1700nm 0.08as"}


def _table(root: Path, figure: str, profile: str) -> list[dict]:
    """A figure's table, without the points of a campaign in progress that do not have
    all their atmospheres yet (a partial mean is not comparable with the others)."""
    path = root / figure / profile / "table.csv"
    if not path.exists():
        return []
    with open(path) as handle:
        rows = list(csv.DictReader(handle))
    if rows and "n_seeds" in rows[0]:
        full = max(int(r["n_seeds"]) for r in rows)
        partial = [r for r in rows if int(r["n_seeds"]) < full]
        if partial:
            print(
                f"{figure}: leaving out {len(partial)} point(s) with fewer than {full} "
                "atmospheres: " + ", ".join(f"{r['curve']}@{r['x']}" for r in partial),
                file=sys.stderr,
            )
            rows = [r for r in rows if int(r["n_seeds"]) == full]
    return rows


def _curve(rows: list[dict], name: str) -> tuple[np.ndarray, np.ndarray]:
    pts = sorted((float(r["x"]), float(r["strehl_mean"])) for r in rows if r["curve"] == name)
    return np.array([p[0] for p in pts]), np.array([p[1] for p in pts])


def crossing(x: np.ndarray, s: np.ndarray, level: float) -> float | None:
    """First x where the (decreasing) curve falls below ``level``, interpolated."""
    for i in range(1, len(x)):
        if s[i - 1] >= level > s[i]:
            return float(x[i - 1] + (s[i - 1] - level) * (x[i] - x[i - 1]) / (s[i - 1] - s[i]))
    return None


def _fmt(value: float | None, unit: str = "") -> str:
    return "beyond range" if value is None else f"{value:.2f}{unit}"


def _at(x: np.ndarray, s: np.ndarray) -> dict[float, float]:
    return dict(zip(x.tolist(), s.tolist(), strict=True))


def _offset(mb, sb, mc, sc, ref: float) -> tuple[float | None, str]:
    """Magnitude offset of curve c beyond curve b at Strehl ``ref`` (lower bound if c
    never falls below it)."""
    cb, cc = crossing(mb, sb, ref), crossing(mc, sc, ref)
    if cb is None:
        return None, "beyond range"
    if cc is None:
        if sc[-1] >= ref:
            return None, f"> {mc[-1] - cb:.2f} mag (still above it at mag {mc[-1]:g})"
        return None, "beyond range"
    return cc - cb, f"{cc - cb:.2f} mag (mag {cb:.2f} -> {cc:.2f})"


def _photon_curve(rows: list[dict], name: str) -> tuple[np.ndarray, np.ndarray]:
    """log10(total photons per frame) and Strehl of one curve, by photons."""
    column = "photons_per_frame_total" if rows and "photons_per_frame_total" in rows[0] else "x"
    pts = sorted((float(r[column]), float(r["strehl_mean"])) for r in rows if r["curve"] == name)
    return np.log10([p[0] for p in pts]), np.array([p[1] for p in pts])


def _equal_photons(fig5: list[dict]) -> tuple[list[str], bool]:
    """Combined against the better single band at the same total photons per frame,
    read at the single-band curves' photon values inside the combined curve's range
    (linear in log photons: a two-band run at magnitude m has twice the photons of a
    one-band run at m, so the curves are not sampled at the same abscissae)."""
    curves = {c: _photon_curve(fig5, c) for c in ("combined", "single-500", "single-1700")}
    if any(len(x) < 2 for x, _ in curves.values()):
        return [], True
    xc, sc = curves["combined"]
    x5, s5 = curves["single-500"]
    x17, s17 = curves["single-1700"]
    lo, hi = max(xc[0], x5[0], x17[0]), min(xc[-1], x5[-1], x17[-1])
    at = [x for x in x5 if lo <= x <= hi]
    if len(at) > 4:  # brightest, faintest and two between
        at = [at[i] for i in np.linspace(0, len(at) - 1, 4).round().astype(int)]
    parts, ok = [], True
    for x in at:
        best = max(np.interp(x, x5, s5), np.interp(x, x17, s17))
        comb = float(np.interp(x, xc, sc))
        ok &= bool(comb >= best - EQUAL_PHOTONS)
        parts.append(f"{10**x:.3g}: combined {comb:.3f} vs best single {best:.3f}")
    return parts, ok


def _beyond_the_paper(fig6: list[dict]) -> tuple[str, str, str, str] | None:
    """Our weighted and MMSE reconstructions against the paper's combined one."""
    curves = {c: _at(*_curve(fig6, c)) for c in ("combined", "weighted", "mmse", "summed")}
    common = sorted(set.intersection(*(set(v) for v in curves.values())))
    if len(common) < 2:
        return None
    faint = [m for m in common if m >= 13]
    if not faint:
        return None
    text = "; ".join(
        f"mag {m:g}: combined {curves['combined'][m]:.3f}, weighted "
        f"{curves['weighted'][m]:.3f}, mmse {curves['mmse'][m]:.3f}, summed "
        f"{curves['summed'][m]:.3f}"
        for m in faint[-3:]
    )
    best = max(max(curves["weighted"][m], curves["mmse"][m]) - curves["combined"][m] for m in faint)
    return (
        "better combinations than the paper's (our addition)",
        '"several ways of combining signals ... may improve performance further"',
        text,
        f"up to {best:+.3f} Strehl over combined at mag >= 13",
    )


def claims(root: Path, profile: str, level: float) -> list[tuple[str, str, str, str]]:
    out = []
    fig3 = _table(root, "fig3_strehl_vs_magnitude", profile)
    fig4 = _table(root, "fig4_optical_gains", profile)
    fig5 = _table(root, "fig5_strehl_vs_photons", profile)
    fig6 = _table(root, "fig6_strehl_vs_magnitude_schemes", profile)
    if not fig3 and fig6:
        # a root holding figure 6 alone (results/paper_tuned): its own single-band
        # curves are the 0.08" bands of figure 3 (the same configurations); the
        # modulation row then has no 0.16" curves and is left out
        fig3 = [
            {**r, "curve": FIG6_SINGLE_BANDS[r["curve"]]}
            for r in fig6
            if r["curve"] in FIG6_SINGLE_BANDS
        ]
    if fig3:
        m5, s5 = _curve(fig3, "500nm 0.08as")
        m17, s17 = _curve(fig3, "1700nm 0.08as")
        a5, a17 = _at(m5, s5), _at(m17, s17)
        w5 = _at(*_curve(fig3, "500nm 0.16as"))
        w17 = _at(*_curve(fig3, "1700nm 0.16as"))
        mags = sorted(set(a5) & set(a17))
        if len(mags) > 1:
            lo, mid, hi = mags[0], mags[1], mags[-1]
            bright_mags = [m for m in mags if m <= 11.0]
            # the loss is read at the faintest magnitude of the plateau: show that one
            end = bright_mags[-1] if len(bright_mags) > 1 else mid
            plateau = (
                f"mag {lo:g} -> {end:g}: 1700 {a17[lo]:.3f} -> {a17[end]:.3f}, "
                f"500 {a5[lo]:.3f} -> {a5[end]:.3f}"
            )
            if len(bright_mags) > 1:
                b = bright_mags[-1]
                loss = max(a17[lo] - a17[b], a5[lo] - a5[b])
                verdict = (
                    f"agrees (loss {loss:.3f} < {PLATEAU_LOSS:g})"
                    if loss < PLATEAU_LOSS
                    else f"differs: {loss:.2f} lost by mag {b:g} (tolerance {PLATEAU_LOSS:g})"
                )
            else:
                verdict = (
                    f"not resolved by this profile (no magnitude in ({lo:g}, 11]); the 500 nm "
                    f"curve loses {a5[lo] - a5[mid]:.3f} by mag {mid:g}"
                )
            out.append(
                (
                    "bright plateau",
                    "flat Strehl at small magnitudes (photon noise negligible)",
                    plateau,
                    verdict,
                )
            )
            out.append(
                (
                    "drop beyond magnitude ~11",
                    "Strehl falls above mag 11 as WFS noise dominates",
                    f"mag {hi:g}: 1700 {a17[hi]:.3f}, 500 {a5[hi]:.3f}",
                    ("agrees" if a17[hi] < a17[lo] - DROP and a5[hi] < a5[lo] - DROP else "differs")
                    + f" (both fall by > {DROP:g})",
                )
            )
            bright = "1700" if a17[lo] > a5[lo] else "500"
            faint = "500" if a5[hi] > a17[hi] else "1700"
            cross = [m for m in mags if a5[m] > a17[m]]

            def best_first(m: float, name: str) -> str:
                # the band named best first, then the other
                pair = (a17[m], a5[m]) if name == "1700" else (a5[m], a17[m])
                return f"{pair[0]:.3f} vs {pair[1]:.3f}"

            out.append(
                (
                    "1700 nm best bright, 500 nm best faint",
                    "1700 better at high flux, 500 lets the PWFS go fainter",
                    f"mag {lo:g}: {bright} best ({best_first(lo, bright)}); mag {hi:g}: "
                    f"{faint} best ({best_first(hi, faint)}); 500 ahead from mag "
                    f"{cross[0] if cross else '-'}",
                    "agrees" if (bright, faint) == ("1700", "500") else "differs",
                )
            )
            ref = level * max(a17[lo], a5[lo])
            gain, text = _offset(m17, s17, m5, s5, ref)
            out.append(
                (
                    "~0.5 mag from band choice",
                    "~0.5 mag (500 instead of 1700 at faint magnitudes)",
                    f"at Strehl {ref:.3f} ({level:g} x the best bright Strehl): {text}",
                    "-"
                    if gain is None
                    else (
                        "agrees" if BAND_CHOICE_MAG[0] <= gain <= BAND_CHOICE_MAG[1] else "differs"
                    )
                    + f" ({BAND_CHOICE_MAG[0]:g}-{BAND_CHOICE_MAG[1]:g} mag)",
                )
            )
            wm = sorted(set(w5) & set(w17) & set(mags))
            if len(wm) > 1:
                b, f = wm[0], wm[-1]
                bright_ok = w17[b] >= a17[b] - 0.005 and w5[b] >= a5[b] - 0.005
                faint_ok = w17[f] < a17[f] and w5[f] < a5[f]
                out.append(
                    (
                        "larger modulation better bright, smaller better faint",
                        '0.16" better on the bright plateau, 0.08" at low flux',
                        f'mag {b:g}: 1700 {w17[b]:.3f} (0.16") vs {a17[b]:.3f} (0.08"), 500 '
                        f"{w5[b]:.3f} vs {a5[b]:.3f}; mag {f:g}: 1700 {w17[f]:.3f} vs "
                        f"{a17[f]:.3f}, 500 {w5[f]:.3f} vs {a5[f]:.3f}",
                        "agrees"
                        if bright_ok and faint_ok
                        else "faint agrees; bright: no gain within noise"
                        if faint_ok
                        else "differs",
                    )
                )
    if fig3 and fig6:
        mc, sc = _curve(fig6, "combined")
        if len(mc) > 1 and len(m17) > 1:
            ref = level * max(s17[0], s5[0])
            g5, t5 = _offset(m5, s5, mc, sc, ref)
            _, t17 = _offset(m17, s17, mc, sc, ref)
            ac = _at(mc, sc)
            hi = max(set(ac) & set(_at(m17, s17)) & set(_at(m5, s5)))
            out.append(
                (
                    "~1 mag from combining",
                    "~1 mag (combined vs a single band)",
                    f"at Strehl {ref:.3f}: combined vs 500: {t5}; vs 1700: {t17}; mag {hi:g}: "
                    f"combined {ac[hi]:.3f}, 1700 {_at(m17, s17)[hi]:.3f}, "
                    f"500 {_at(m5, s5)[hi]:.3f}",
                    (
                        "agrees"
                        if g5 is not None and COMBINING_MAG[0] <= g5 <= COMBINING_MAG[1]
                        else "at least as much (lower bound)"
                        if g5 is None and "still above" in t5
                        else "differs"
                    )
                    + f" ({COMBINING_MAG[0]:g}-{COMBINING_MAG[1]:g} mag over 500 nm)",
                )
            )
            both = sorted(set(ac) & set(a5) & set(a17))
            lo_b, hi_b = both[0], both[-1]
            margins = {m: ac[m] - max(a5[m], a17[m]) for m in (lo_b, hi_b)}
            out.append(
                (
                    "combined better in both low and high flux",
                    "the conclusion: better performance in both low and high flux",
                    f"mag {lo_b:g}: combined {ac[lo_b]:.3f} vs best band "
                    f"{max(a5[lo_b], a17[lo_b]):.3f} ({margins[lo_b]:+.3f}); mag {hi_b:g}: "
                    f"{ac[hi_b]:.3f} vs {max(a5[hi_b], a17[hi_b]):.3f} ({margins[hi_b]:+.3f})",
                    (
                        "agrees"
                        if min(margins.values()) >= -BOTH_ENDS
                        else "bright end differs"
                        if margins[lo_b] < -BOTH_ENDS and margins[hi_b] >= -BOTH_ENDS
                        else "differs"
                    )
                    + f" (combined >= best band - {BOTH_ENDS:g} at both ends)",
                )
            )
    if fig5:
        parts, ok = _equal_photons(fig5)
        if parts:
            out.append(
                (
                    "combined at the level of the best band, equal photons",
                    '"at the level of the best of PWFS500 and PWFS1700"',
                    "; ".join(parts),
                    ("agrees" if ok else "differs") + f" (within {EQUAL_PHOTONS:g} of the best)",
                )
            )
    if fig6:
        beyond = _beyond_the_paper(fig6)
        if beyond:
            out.append(beyond)
    if fig4:
        g = {(float(r["wavelength_nm"]), int(r["kl_mode"])): r for r in fig4}
        paper = {(500.0, 16): 0.33, (1700.0, 16): 0.93, (500.0, 305): 0.39, (1700.0, 305): 0.80}
        for mode in (16, 305):
            a, b = g.get((500.0, mode)), g.get((1700.0, mode))
            if a and b:
                fa, fb = float(a["gain_closed_loop_fit"]), float(b["gain_closed_loop_fit"])
                ours = (
                    f"fit {fa:.2f} / {fb:.2f}; feedback-free "
                    f"{float(a['gain_feedback_free']):.2f} / {float(b['gain_feedback_free']):.2f}"
                )
                worst = max(abs(fa - paper[(500.0, mode)]), abs(fb - paper[(1700.0, mode)]))
                close = worst <= OG_TOLERANCE
                out.append(
                    (
                        f"optical gains KL {mode} (500 / 1700)",
                        f"{paper[(500.0, mode)]:.2f} / {paper[(1700.0, mode)]:.2f}",
                        ours,
                        ("agrees" if close else "differs")
                        + f" (fit within {worst:.2f} of the paper, tolerance {OG_TOLERANCE:g})",
                    )
                )
    return out


def composite_figure(root: Path, profile: str, png: Path) -> Path:
    """Strehl vs magnitude of every scheme: figure 6's schemes with figure 3's 0.08"
    single-band curves (the quick profile of figure 6 does not repeat them)."""
    # Only the figure needs matplotlib (and its Agg backend, chosen before pyplot):
    # the claims table is computed without it.
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig3 = _table(root, "fig3_strehl_vs_magnitude", profile)
    fig6 = _table(root, "fig6_strehl_vs_magnitude_schemes", profile)
    curves = {"single-500": (fig3, "500nm 0.08as"), "single-1700": (fig3, "1700nm 0.08as")}
    curves.update({c: (fig6, c) for c in dict.fromkeys(r["curve"] for r in fig6)})
    f, ax = plt.subplots(figsize=(6.4, 4.2))
    for label, (rows, name) in curves.items():
        x, y = _curve(rows, name)
        if len(x):
            ax.plot(x, y, "o-", ms=3, label=label)
    ax.set_xlabel("guide star magnitude (V)")
    ax.set_ylabel("long-exposure Strehl at 1650 nm")
    ax.set_ylim(0, 1)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(f"Strehl vs magnitude, all schemes, 160 phase px ({profile} profile)", fontsize=9)
    f.tight_layout()
    f.savefig(png, dpi=90)
    plt.close(f)
    return png


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("root", type=Path, nargs="?", default=Path("runs/paper"))
    parser.add_argument("--profile", default="quick")
    parser.add_argument("--level", type=float, default=0.9)
    parser.add_argument("--figure", type=Path, help="also write the all-schemes PNG here")
    args = parser.parse_args()
    tables = sorted(args.root.glob(f"*/{args.profile}/table.csv"))
    if not tables:
        print(
            f"paper_claims: no figure table under {args.root} for profile {args.profile!r} "
            f"(expected {args.root}/<figure>/{args.profile}/table.csv: run `soapy_pwfs paper "
            "... --tables-only --out` into it, or pass the right root and --profile)",
            file=sys.stderr,
        )
        return 2
    rows = claims(args.root, args.profile, args.level)
    if args.figure:
        composite_figure(args.root, args.profile, args.figure)
    print("| claim | paper | ours (" + args.profile + " profile) | verdict |")
    print("|---|---|---|---|")
    for row in rows:
        print("| " + " | ".join(row) + " |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
