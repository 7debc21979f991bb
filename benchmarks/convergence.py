"""Convergence study of the pyramid numerics (docs/convergence.md).

For 500 and 1700 nm at 0.08" modulation, the modal sensitivity curve s_j / s_tip
(Zernike Noll 2-120) and the tilt response are computed while one numerical axis is
refined at a time from the shipped default (modulation points, focal sampling, pupil
edge, phase sampling, propagation method), and then for a candidate converged
combination refined once more along every axis. Each case is one JSON file under the
output folder, written as soon as it is computed; a rerun skips finished cases.

    nice -n 10 python benchmarks/convergence.py                 # whole study
    python benchmarks/convergence.py --stage axes --bands 1700   # part of it
    python benchmarks/convergence.py --report                    # tables only

Results: ``benchmarks/results/convergence/cases/*.json`` and ``summary.csv``.
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
import time
from dataclasses import replace
from pathlib import Path

from soapy_pwfs.analysis.convergence import (
    PAPER_OPTICS,
    Numerics,
    modulation_points_for_spacing,
    relative_change,
    sensitivity_and_tilt,
)
from soapy_pwfs.optics.geometry import make_geometry
from soapy_pwfs.optics.pyramid import modulation_radius_lambda_over_d
from soapy_pwfs.runtime.cache import atomic_write_text

OUT = Path(__file__).parent / "results" / "convergence"
DEFAULT = Numerics()

#: Levels of each axis, coarse to fine (the first is the shipped default).
AXES = {
    "modulation points (spacing, lambda/D)": [
        replace(DEFAULT, point_spacing_lambda_over_d=p) for p in (1.0, 0.5, 0.25, 0.125)
    ],
    "focal sampling (px per lambda/D)": [
        replace(DEFAULT, focal_sampling=f) for f in (None, 3.3, 4.4, 6.6)
    ],
    "pupil edge": [replace(DEFAULT, pupil_edge=e) for e in ("binary", "grey")],
    "phase sampling (px across pupil)": [replace(DEFAULT, oversampling=k) for k in (2, 3, 4, 6)],
    "phase sampling, grey edge": [
        replace(DEFAULT, oversampling=k, pupil_edge="grey") for k in (2, 3, 4, 6)
    ],
    "propagation (focal 2.2 / 4.4)": [
        DEFAULT,
        replace(DEFAULT, method="direct"),
        replace(DEFAULT, focal_sampling=4.4),
        replace(DEFAULT, focal_sampling=4.4, method="direct"),
    ],
}

#: Candidate converged numerics (the `accuracy` profile: focal 4.4, spacing 0.25,
#: binary edge) at the default phase sampling, and its one-step refinements.
ACCURACY = Numerics(focal_sampling=4.4, point_spacing_lambda_over_d=0.25)
COMBINATION = {
    "accuracy profile (80 px)": ACCURACY,
    "  + finer points (0.125)": replace(ACCURACY, point_spacing_lambda_over_d=0.125),
    "  + finer focal (6.6)": replace(ACCURACY, focal_sampling=6.6),
    "  + finer phase (160 px)": replace(ACCURACY, oversampling=4),
    "  + grey edge": replace(ACCURACY, pupil_edge="grey"),
    "default (80 px)": DEFAULT,
    "default at 160 px": replace(DEFAULT, oversampling=4),
}


def cost(numerics: Numerics, wavelength_nm: float) -> float:
    """Relative cost of a case: modulation points x FFT area (millions)."""
    o = PAPER_OPTICS
    g = make_geometry(
        o["detector_pupil_px"],
        numerics.oversampling,
        o["pupil_separation_px"],
        focal_sampling=numerics.focal_sampling,
    )
    r = modulation_radius_lambda_over_d(0.08, wavelength_nm, o["diameter_m"])
    points = modulation_points_for_spacing(r, numerics.point_spacing_lambda_over_d)
    factor = 4.0 if numerics.method == "direct" else 1.0  # unbatched numpy FFTs
    return factor * points * g.fft_size**2 / 1e6


def case_path(out: Path, numerics: Numerics, wavelength_nm: float) -> Path:
    return out / "cases" / f"{wavelength_nm:g}nm_{numerics.label()}.json"


def compute(out: Path, numerics: Numerics, wavelength_nm: float, threads: int | None) -> dict:
    path = case_path(out, numerics, wavelength_nm)
    if path.exists():
        return json.loads(path.read_text())
    t0 = time.perf_counter()
    result = sensitivity_and_tilt(numerics, wavelength_nm, threads=threads)
    result["wall_s"] = time.perf_counter() - t0
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(path, json.dumps(result))
    print(f"  {wavelength_nm:g} nm {numerics.label()}: {result['wall_s']:.1f} s", file=sys.stderr)
    return result


def _fmt(x: float) -> str:
    return f"{100 * x:.2f} %"


def report(out: Path, bands: list[float]) -> str:
    """Markdown tables of every finished case, and summary.csv."""
    lines, rows = [], []
    for w in bands:
        lines.append(f"\n### {w:g} nm\n")
        for axis, levels in {**AXES, "combination": list(COMBINATION.values())}.items():
            results = [
                json.loads(p.read_text()) if (p := case_path(out, n, w)).exists() else None
                for n in levels
            ]
            names = list(COMBINATION) if axis == "combination" else None
            lines.append(f"**{axis}**\n")
            lines.append(
                "| level | FFT | points | change vs previous: curve median / max (Noll) "
                "| tilt max | vs finest: curve median / max | tilt max |"
            )
            lines.append("|---|---|---|---|---|---|---|")
            finest = next((r for r in reversed(results) if r is not None), None)
            if axis == "combination":
                finest = results[0]
            prev = None
            for i, (n, r) in enumerate(zip(levels, results, strict=True)):
                if r is None:
                    continue
                level = names[i] if names else n.label()
                if axis == "combination" and i > 0:
                    ref = results[0]
                    c = relative_change(r, ref) if ref else None
                    step = "- | -"
                else:
                    c = relative_change(r, finest) if finest else None
                    step = (
                        f"{_fmt((d := relative_change(r, prev))['curve_median'])} / "
                        f"{_fmt(d['curve_max'])} ({d['curve_max_noll']}) | {_fmt(d['tilt_max'])}"
                        if prev
                        else "- | -"
                    )
                    if axis == "combination":
                        step = "- | -"
                vs = (
                    f"{_fmt(c['curve_median'])} / {_fmt(c['curve_max'])} ({c['curve_max_noll']})"
                    f" | {_fmt(c['tilt_max'])}"
                    if c
                    else "- | -"
                )
                lines.append(
                    f"| {level} | {r['fft_size']} | {r['modulation_points']} | {step} | {vs} |"
                )
                rows.append(
                    {
                        "wavelength_nm": w,
                        "axis": axis,
                        "level": level,
                        "fft": r["fft_size"],
                        "points": r["modulation_points"],
                        "phase_px": r["phase_px"],
                        **{f"vs_ref_{k}": v for k, v in (c or {}).items()},
                        "wall_s": round(r.get("wall_s", float("nan")), 2),
                    }
                )
                if axis != "combination":
                    prev = r
            lines.append("")
    if rows:
        keys = list(dict.fromkeys(k for r in rows for k in r))
        with open(out / "summary.csv", "w", newline="") as handle:
            writer = csv.DictWriter(handle, fieldnames=keys)
            writer.writeheader()
            writer.writerows(rows)
    return "\n".join(lines)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--bands", type=float, nargs="*", default=[1700.0, 500.0])
    parser.add_argument("--stage", choices=("axes", "combination", "all"), default="all")
    parser.add_argument("--out", type=Path, default=OUT)
    parser.add_argument("--threads", type=int, default=None)
    parser.add_argument("--report", action="store_true", help="print the tables only")
    parser.add_argument(
        "--max-cost", type=float, default=float("inf"), help="skip cases above this cost"
    )
    args = parser.parse_args()
    if not args.report:
        plan = []
        if args.stage in ("axes", "all"):
            plan += [n for levels in AXES.values() for n in levels]
        if args.stage in ("combination", "all"):
            plan += list(COMBINATION.values())
        # Cheapest cases first (cost ~ points x FFT area), so an interrupted study
        # still has every axis at its coarse levels; a rerun resumes where it stopped.
        cases = [(cost(n, w), w, n) for w in args.bands for n in dict.fromkeys(plan)]
        for c, w, n in sorted(cases, key=lambda item: item[0]):
            if c > args.max_cost:
                print(
                    f"  skipped (cost {c:.0f} > --max-cost): {w:g} nm {n.label()}", file=sys.stderr
                )
                continue
            compute(args.out, n, w, args.threads)
    text = report(args.out, args.bands)
    (args.out / "tables.md").write_text(text + "\n")
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
