"""What the loop's optional work costs at 160 phase px: loop frame over WFS frame with
and without the modal telemetry and the cubic screen read-out, interleaved rounds.

    python benchmarks/loop_levers_160px.py      # ~40 s; run on an otherwise idle machine

(The other rows of the table in docs/performance.md -- side work started beside the
optics, side threads at a lower priority -- were a one-off experiment on a branch of
soapy_pwfs/loop.py: both were no better, and the code was not kept.)
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from soapy_pwfs.bench import loop_overhead
from soapy_pwfs.config import load_config
from soapy_pwfs.loop import Simulation

ROOT = Path(__file__).resolve().parents[1]
CASES = {
    "as shipped": {},
    "no modal telemetry": {"output.save_modal_telemetry": False},
    "no telemetry, linear screen": {
        "output.save_modal_telemetry": False,
        "atmosphere.interpolation_order": 1,
    },
}


def main() -> None:
    sims = {}
    for name, overrides in CASES.items():
        config = load_config(
            ROOT / "conf" / "mkid_500_1700.yaml", {"loop.burn_in_frames": 5, **overrides}
        )
        sims[name] = Simulation(config)
        sims[name].run(frames=10)
    ratios: dict[str, list[float]] = {name: [] for name in CASES}
    for _ in range(3):
        for name, sim in sims.items():
            ratios[name].append(loop_overhead(sim, rounds=2, frames=20)["loop_over_wfs"])
    for name, values in ratios.items():
        print(f"{name}: {np.round(values, 3)} median {np.median(values):.3f}")


if __name__ == "__main__":
    main()
