"""Closed-loop frame over WFS frame at 160 phase px (issue 9), interleaved in one process.

Three loops on the same components (conf/mkid_500_1700.yaml, 2 bands, 500 modes,
modal telemetry on): the loop and science camera of a baseline commit (read from git),
this tree's loop projecting the true modes frame by frame (bit-identical to the
baseline) and in blocks of 32 frames (the default). Each round times the WFS frame
(the optics alone) before and after the three loops; ratios are per round, medians over
rounds. Also the process CPU time per frame (all threads), which a shared machine
disturbs less than wall time. Ratios only, never absolute times, on a shared machine:

    python benchmarks/loop_overhead_160px.py [--baseline e9a02c1] [--rounds 8]
"""

from __future__ import annotations

import argparse
import importlib.util
import resource
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

import soapy_pwfs.loop as this_loop
from soapy_pwfs.bench import repeat_ms
from soapy_pwfs.config import load_config
from soapy_pwfs.loop import Simulation
from soapy_pwfs.optics.fft import FFTBackend
from soapy_pwfs.runtime.threads import single_threaded_blas

ROOT = Path(__file__).resolve().parents[1]


def baseline_module(commit: str, path: str, folder: Path):
    """A module of the package as it was at ``commit`` (loaded beside the current one)."""
    text = subprocess.run(
        ["git", "show", f"{commit}:{path}"], cwd=ROOT, capture_output=True, text=True, check=True
    ).stdout
    file = folder / f"baseline_{Path(path).stem}.py"
    file.write_text(text)
    spec = importlib.util.spec_from_file_location(file.stem, file)
    module = importlib.util.module_from_spec(spec)
    sys.modules[file.stem] = module  # dataclasses look their module up there
    spec.loader.exec_module(module)
    return module


def cpu_s() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def timed_loop(sim, frames: int) -> tuple[float, float]:
    """(wall ms per frame, CPU ms per frame from the first to the last frame)."""
    cpus = []
    result = sim.run(frames=frames, on_frame=lambda k, n, s: cpus.append(cpu_s()))
    return 1e3 * result.seconds_per_frame, 1e3 * (cpus[-1] - cpus[0]) / (frames - 1)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--baseline", default="e9a02c1")
    parser.add_argument("--rounds", type=int, default=8)
    parser.add_argument("--frames", type=int, default=20)
    args = parser.parse_args()
    cfg = load_config(ROOT / "conf" / "mkid_500_1700.yaml", {"loop.burn_in_frames": 10})
    new = Simulation(cfg)
    c = new.components
    with tempfile.TemporaryDirectory() as folder:
        old_loop = baseline_module(args.baseline, "soapy_pwfs/loop.py", Path(folder))
        old_sci = baseline_module(args.baseline, "soapy_pwfs/physics/science.py", Path(folder))
    num = cfg.numerics
    old_science = old_sci.ScienceCamera(
        c.pupil,
        cfg.science.wavelength_nm,
        cfg.science.padding,
        cfg.loop.burn_in_frames,
        backend=FFTBackend(num.precision, threads=1, planner=num.fft_planner),
    )
    old = old_loop.Simulation(cfg, components=c)
    science = c.science
    opd = c.atmosphere.opd_nm()

    def run_old():
        c.science = old_science
        try:
            return timed_loop(old, args.frames)
        finally:
            c.science = science

    def run_new(block: int):
        this_loop.TRUE_MODE_BLOCK_FRAMES = block
        return timed_loop(new, args.frames)

    def wfs() -> tuple[float, float]:
        with single_threaded_blas():
            c0 = cpu_s()
            times = repeat_ms(lambda: c.pyramid.intensity(opd), args.frames)
            return float(np.median(times)), 1e3 * (cpu_s() - c0) / (args.frames + 1)

    default_block = this_loop.TRUE_MODE_BLOCK_FRAMES
    run_old(), run_new(1), run_new(default_block), wfs()  # plans, caches
    rows = []
    for r in range(args.rounds):
        before = wfs()
        loops = [run_old(), run_new(1), run_new(default_block)]
        after = wfs()
        w = [(a + b) / 2 for a, b in zip(before, after, strict=True)]
        rows.append([w[0], w[1]] + [x for pair in loops for x in pair])
        print(
            f"round {r}: wfs {w[0]:.1f} ms | loop/wfs baseline {loops[0][0] / w[0]:.3f} "
            f"bit-exact {loops[1][0] / w[0]:.3f} blocked {loops[2][0] / w[0]:.3f} | "
            f"CPU ms/frame wfs {w[1]:.1f} baseline {loops[0][1]:.1f} bit-exact "
            f"{loops[1][1]:.1f} blocked {loops[2][1]:.1f}",
            flush=True,
        )
    a = np.array(rows)
    med = np.median
    print(
        f"median over {args.rounds} rounds: wall loop/wfs baseline {med(a[:, 2] / a[:, 0]):.3f}, "
        f"bit-exact {med(a[:, 4] / a[:, 0]):.3f}, blocked {med(a[:, 6] / a[:, 0]):.3f}; "
        f"CPU loop/wfs baseline {med(a[:, 3] / a[:, 1]):.3f}, bit-exact "
        f"{med(a[:, 5] / a[:, 1]):.3f}, blocked {med(a[:, 7] / a[:, 1]):.3f} "
        f"(wfs frame median {med(a[:, 0]):.1f} ms: the machine's load)"
    )


if __name__ == "__main__":
    sys.exit(main())
