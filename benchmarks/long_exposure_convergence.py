"""How many frames the paper campaign needs: long-exposure Strehl against run length.

One atmosphere per case, a long run, and the long-exposure Strehl of the frames after
burn-in read at checkpoints (the science camera's running sum, copied at each), so one
run gives the whole curve. Cases: the cheapest and the dearest kinds of the campaign at
a bright and a faint magnitude::

    python benchmarks/long_exposure_convergence.py [--frames 3200] [--case NAME ...]

Writes ``benchmarks/results/long_exposure_convergence/<case>.json`` (one per case, so
cases can run as parallel processes) and prints a table.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "benchmarks" / "results" / "long_exposure_convergence"
BASE = {"wfs.oversampling": 4}
SINGLE_500 = {
    "control.scheme": "single",
    "control.band": 0,
    "wfs.wavelengths_nm": [500],
    "wfs.bandwidths_nm": [50],
}
SINGLE_1700 = {**SINGLE_500, "wfs.wavelengths_nm": [1700], "wfs.bandwidths_nm": [170]}
CASES = {
    "single1700_mag8": {**SINGLE_1700, "photometry.magnitude": 8},
    "single1700_mag13": {**SINGLE_1700, "photometry.magnitude": 13},
    "single500_mag13": {**SINGLE_500, "photometry.magnitude": 13},
    "combined_mag14": {"control.scheme": "combined", "photometry.magnitude": 14},
}
BURN_IN = 200
CHECKPOINTS = (250, 500, 1000, 1500, 1800, 2400, 3000)


def run_case(name: str, frames: int) -> dict:
    from soapy_pwfs.config.loader import load_config
    from soapy_pwfs.loop import Simulation

    overrides = {**BASE, **CASES[name], "loop.frames": frames, "loop.burn_in_frames": BURN_IN}
    sim = Simulation(load_config(ROOT / "conf" / "mkid_500_1700.yaml", overrides))
    science = sim.components.science
    wanted = {BURN_IN + n for n in CHECKPOINTS if BURN_IN + n <= frames}
    curve: dict[int, float] = {}

    def checkpoint(k: int, total: int, strehl: float) -> None:
        if k + 1 in wanted:
            curve[k + 1 - BURN_IN] = science.long_exposure_strehl

    result = sim.run(on_frame=checkpoint)
    row = {
        "case": name,
        "overrides": overrides,
        "burn_in_frames": BURN_IN,
        "long_exposure_strehl_after": {str(n): s for n, s in sorted(curve.items())},
        "seconds_per_frame": result.seconds_per_frame,
    }
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / f"{name}.json").write_text(json.dumps(row, indent=1))
    return row


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=BURN_IN + CHECKPOINTS[-1])
    parser.add_argument("--case", action="append", choices=sorted(CASES))
    parser.add_argument("--table-only", action="store_true")
    args = parser.parse_args()
    if not args.table_only:
        for name in args.case or CASES:
            run_case(name, args.frames)
    rows = [json.loads(p.read_text()) for p in sorted(OUT.glob("*.json"))]
    print("long-exposure Strehl after N frames (burn-in excluded); last column: the")
    print("largest |S(N) - S(longest)| for N >= 1000")
    for row in rows:
        curve = {int(k): v for k, v in row["long_exposure_strehl_after"].items()}
        last = curve[max(curve)]
        text = "  ".join(f"{n}:{s:.4f}" for n, s in curve.items())
        tail = max(abs(s - last) for n, s in curve.items() if n >= 1000)
        print(f"{row['case']:<18} {text}   {tail:.4f}")


if __name__ == "__main__":
    main()
