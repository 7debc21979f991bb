"""Issue 9's two speed targets at the campaign's sampling (160 phase px), idle machine:

* the 2-band WFS frame (40 + 12 points) against its FFT floor (target <= 1.2x), and the
  1-band 500 nm frame (40 points) for comparison;
* the closed-loop frame of conf/mkid_500_1700.yaml against its WFS frame, interleaved
  rounds (target <= 1.15x).

    python benchmarks/speed_targets_160px.py     # ~2 min; writes results/speed_targets_160px.json
"""

from __future__ import annotations

import json
import time
from pathlib import Path

from soapy_pwfs.bench import loop_overhead, machine_info, wfs_case
from soapy_pwfs.config import load_config
from soapy_pwfs.loop import Simulation

ROOT = Path(__file__).resolve().parents[1]
KEYS = ("bands_nm", "points", "wfs_frame_ms", "fft_floor_ms", "ratio_to_floor", "unreliable")


def main() -> None:
    out = {"machine": machine_info(), "date": time.strftime("%Y-%m-%d %H:%M"), "wfs": []}
    for bands in ([500.0, 1700.0], [500.0]):
        case = wfs_case(40, 4, bands, repeats=20)
        out["wfs"].append({k: case[k] for k in KEYS})
        print(out["wfs"][-1], flush=True)
    config = load_config(ROOT / "conf" / "mkid_500_1700.yaml", {"loop.burn_in_frames": 5})
    sim = Simulation(config)
    sim.run(frames=10)
    out["loop"] = loop_overhead(sim, rounds=7, frames=20)
    print(out["loop"], flush=True)
    path = ROOT / "benchmarks" / "results" / "speed_targets_160px.json"
    path.write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
