"""Convergence of the broadband pyramid in the number of wavelength samples (docs/broadband.md).

For bands of 10 %, 30 % and 60 % fractional width at 500 and 1700 nm (0.08"
modulation, 80 phase px, flat photon spectrum per nm), the modal sensitivity curve,
the slopes of a 150 nm RMS aberration and the tilt response are computed with
K = 1, 2, 3, 5, 9, 17 samples per band for both placement rules (midpoint,
Gauss-Legendre) and compared with a reference of 33 Gauss-Legendre samples. Each case
is one JSON file, written as soon as it is computed; a rerun skips finished cases.

    nice -n 10 python benchmarks/broadband_convergence.py          # the study
    python benchmarks/broadband_convergence.py --report            # the table only

Results: ``benchmarks/results/broadband/convergence/*.json`` and ``table.md``.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from soapy_pwfs.analysis.spectral_convergence import broadband_response, distance
from soapy_pwfs.runtime.cache import atomic_write_text

OUT = Path(__file__).parent / "results" / "broadband" / "convergence"
CENTRES = (500.0, 1700.0)
WIDTHS = (0.1, 0.3, 0.6)
SAMPLES = (1, 2, 3, 5, 9, 17)
RULES = ("midpoint", "gauss_legendre")
REFERENCE = (33, "gauss_legendre")


def _case(centre: float, width: float, k: int, rule: str) -> dict:
    path = OUT / f"c{centre:g}_w{width:g}_k{k}_{rule}.json"
    if path.exists():
        return json.loads(path.read_text())
    t0 = time.perf_counter()
    result = broadband_response(centre, width, k, rule)  # type: ignore[arg-type]
    result["seconds"] = time.perf_counter() - t0
    atomic_write_text(path, json.dumps(result) + "\n")
    print(f"{path.name}: {result['seconds']:.1f} s, {result['points']} points", flush=True)
    return result


def run(report_only: bool) -> str:
    """Compute (unless ``report_only``) and tabulate every case; returns the Markdown."""
    OUT.mkdir(parents=True, exist_ok=True)
    lines = [
        "| band | K | rule | points | s_j median / max | slopes (150 nm) | tilt max |",
        "|---|---|---|---|---|---|---|",
    ]
    for centre in CENTRES:
        for width in WIDTHS:
            ref_path = OUT / f"c{centre:g}_w{width:g}_k{REFERENCE[0]}_{REFERENCE[1]}.json"
            if report_only and not ref_path.exists():
                continue
            reference = _case(centre, width, *REFERENCE)
            for k in SAMPLES:
                for rule in RULES if k > 1 else RULES[:1]:
                    path = OUT / f"c{centre:g}_w{width:g}_k{k}_{rule}.json"
                    if report_only and not path.exists():
                        continue
                    d = distance(_case(centre, width, k, rule), reference)
                    points = json.loads(path.read_text())["points"]
                    lines.append(
                        f"| {centre:g} nm {width:.0%} | {k} | {rule} | {points} | "
                        f"{d['s_median']:.2%} / {d['s_max']:.2%} | {d['slopes_large']:.2%} | "
                        f"{d['tilt_max']:.2%} |"
                    )
    table = "\n".join(lines) + "\n"
    atomic_write_text(OUT / "table.md", table)
    return table


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--report", action="store_true", help="tabulate finished cases only")
    print(run(parser.parse_args().report))


if __name__ == "__main__":
    main()
