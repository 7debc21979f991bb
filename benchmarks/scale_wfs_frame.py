"""One noiseless 2-band WFS frame at a telescope size (issue 23's scaling study).

    python benchmarks/scale_wfs_frame.py D DETECTOR_PX_PER_PUPIL OVERSAMPLING

Prints one JSON line: phase px, FFT size, points per band, frame seconds (minimum of
repeats), set-up seconds and peak RSS. 8 m: 8 40 4; 16 m: 16 80 4; 24 m: 24 120 4;
39 m: 39 250 3 (the sampling rule, r0(500 nm) >= 2 phase px).
"""

import json
import resource
import sys
import time

import numpy as np

from soapy_pwfs.optics import PolychromaticPyramid, make_geometry
from soapy_pwfs.optics.fft import FFTBackend
from soapy_pwfs.runtime.cache import WisdomFile

D, n_det, k = float(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3])
g = make_geometry(n_det, k, 4)
t0 = time.perf_counter()
pyr = PolychromaticPyramid(
    [500.0, 1700.0],
    D,
    0.08,
    g,
    central_obstruction=0.14 if D < 30 else 0.28,
    backend=FFTBackend("single", wisdom=WisdomFile.default("single")),
)
opd = 50 * np.random.default_rng(0).standard_normal((g.n_phase, g.n_phase))
pyr.intensity(opd)
setup = time.perf_counter() - t0
ts = []
for _ in range(3 if D > 20 else 7):
    t = time.perf_counter()
    pyr.intensity(opd)
    ts.append(time.perf_counter() - t)
print(
    json.dumps(
        {
            "D_m": D,
            "phase_px": g.n_phase,
            "fft": g.fft_size,
            "points": [int(p) for p in pyr.n_modulation_points],
            "frame_s": min(ts),
            "setup_s": setup,
            "peak_rss_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
        }
    )
)
