"""Cost of wavelength samples: a K-sample band against its samples propagated one by one.

In one process, interleaved (median of ``--repeats``), for one band (default the paper's
geometry at 160 phase px, a 30 % band at 1125 nm, 0.08"):

* ``t_K``: one noiseless frame of the band with K samples (all through the one shared
  propagator);
* ``t_sum``: the K samples' monochromatic pyramids, each its own frame, summed (what
  "K x one sample's optics" means when each sample has its own point count);
* ``t_1``: the band at its centre (K = 1).

The requirement is ``t_K <= t_sum`` (ratio <= 1). Memory: the peak of Python/NumPy
allocations during one frame (tracemalloc) and the process's peak RSS. Writes
``benchmarks/results/broadband/cost.json``. Timings on a shared machine: only the ratios
within one run mean anything.

    python benchmarks/broadband_cost.py --samples 1 2 3 5 9
"""

from __future__ import annotations

import argparse
import json
import resource
import time
import tracemalloc
from pathlib import Path

import numpy as np

from soapy_pwfs.optics import PolychromaticPyramid, make_geometry
from soapy_pwfs.optics.fft import FFTBackend
from soapy_pwfs.optics.geometry import circular_pupil
from soapy_pwfs.optics.spectral import SpectralSampling
from soapy_pwfs.runtime.cache import atomic_write_text

OUT = Path(__file__).parent / "results" / "broadband" / "cost.json"


def _median_ms(func, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        func()
        times.append(time.perf_counter() - t0)
    return 1e3 * float(np.median(times))


def _peak_mib(func) -> float:
    tracemalloc.start()
    tracemalloc.reset_peak()
    func()
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    return peak / 2**20


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--samples", type=int, nargs="+", default=[1, 2, 3, 5, 9])
    parser.add_argument("--centre-nm", type=float, default=1125.0)
    parser.add_argument("--fractional-width", type=float, default=0.3)
    parser.add_argument("--oversampling", type=int, default=4)
    parser.add_argument("--repeats", type=int, default=7)
    args = parser.parse_args()

    geometry = make_geometry(40, args.oversampling, 4)
    pupil = circular_pupil(geometry.n_phase, 0.14)
    backend = FFTBackend("single")
    rng = np.random.default_rng(0)
    opd = 100.0 * rng.standard_normal((geometry.n_phase,) * 2)
    width = args.fractional_width * args.centre_nm

    def band(k: int) -> PolychromaticPyramid:
        sampling = SpectralSampling.from_bands([args.centre_nm], [width], k)
        return PolychromaticPyramid(
            [args.centre_nm], 8.0, 0.08, geometry, pupil=pupil, backend=backend,
            spectral_sampling=sampling,
        )  # fmt: skip

    cases = []
    for k in args.samples:
        sampled = band(k)
        singles = [
            PolychromaticPyramid([w], 8.0, 0.08, geometry, pupil=pupil, backend=backend)
            for w in (sampled.channel_wavelengths_nm if k > 1 else [args.centre_nm])
        ]
        sampled.intensity(opd)  # plans, JIT
        for p in singles:
            p.intensity(opd)
        t_k, t_sum = [], []
        for _ in range(3):  # interleaved rounds
            t_k.append(_median_ms(lambda s=sampled: s.intensity(opd), args.repeats))
            t_sum.append(
                sum(_median_ms(lambda p=p: p.intensity(opd), args.repeats) for p in singles)
            )
        cases.append(
            {
                "samples": k,
                "points": int(sampled.n_modulation_points.sum()),
                "frame_ms": float(np.median(t_k)),
                "samples_one_by_one_ms": float(np.median(t_sum)),
                "ratio_to_one_by_one": float(np.median(t_k) / np.median(t_sum)),
                "frame_peak_mib": _peak_mib(lambda s=sampled: s.intensity(opd)),
            }
        )
        print(json.dumps(cases[-1]), flush=True)
    t1 = next((c["frame_ms"] for c in cases if c["samples"] == 1), None)
    for c in cases:
        c["ratio_to_k_times_one"] = None if t1 is None else c["frame_ms"] / (c["samples"] * t1)
    result = {
        "centre_nm": args.centre_nm,
        "fractional_width": args.fractional_width,
        "phase_px": geometry.n_phase,
        "fft_size": geometry.fft_size,
        "threads": backend.threads,
        "cases": cases,
        "peak_rss_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
        "note": "one process, interleaved; shared machine: compare ratios only",
    }
    atomic_write_text(OUT, json.dumps(result, indent=1) + "\n")
    print(json.dumps({k: v for k, v in result.items() if k != "cases"}))


if __name__ == "__main__":
    main()
