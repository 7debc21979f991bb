"""Speed and memory benchmarks (``soapy_pwfs bench``); never timed in unit tests.

Each case runs in its own subprocess so its peak memory (``ru_maxrss``) is its own and
the FFT plans and caches of one case do not help the next. Per case:

- ``wfs_frame_ms``: one noiseless modulated frame of every band (minimum of repeats,
  with ``wfs_frame_spread``, slowest / fastest repeat);
- ``fft_floor_ms``: the frame's inverse FFTs alone, done by the fastest FFT this
  machine has, measured in the same run (``fft_floor_implementation`` names it;
  :mod:`soapy_pwfs.bench.fft_floor`);
- ``ratio``: frame time / floor, and time per modulation point;
- ``peak_rss_mib``: peak resident memory of the case's process.

Each closed-loop case also reports ``loop_over_wfs``: its loop frame over its own WFS
frame (the optics alone), measured interleaved in one process (:func:`loop_overhead`),
the issue-9 figure (target <= 1.15 at 160 phase px).

Timings are checked before they are reported (:func:`checked_timings`): a set of
repeats whose slowest is more than ``MAX_SPREAD`` times its fastest, or a frame faster
than the FFTs it contains (the batched floor, or the separable path's own FFTs), says
the machine was disturbed, not how fast the code is. Such a measurement is repeated
(up to ``MAX_ATTEMPTS`` times); if it stays implausible the case is marked
``unreliable`` and left out of the summary.

The closed-loop case builds the paper's configuration with an empty cache (set-up
times) and runs frames (seconds per frame). With ``--peers`` the peer timing scripts in
``../shared/peers`` run in the same session, in their own virtual environment
(``.peers``), so their numbers and ours come from one machine state.
"""

from soapy_pwfs.bench.cases import (
    GAIN_UPDATE_CASES,
    NOMINAL_FRAME_S,
    elt_case,
    gain_probe_cost,
    loop_case,
    loop_overhead,
    optimizer_update_cost,
    shipped_path,
    wfs_case,
)
from soapy_pwfs.bench.fft_floor import (
    FLOOR_MARGIN,
    fft_implementations,
    floor_problem,
    honest_floor,
)
from soapy_pwfs.bench.stream import stream_case
from soapy_pwfs.bench.suite import (
    BAND_SETS,
    NAMED_CASES,
    SAMPLINGS,
    run_benchmarks,
    run_named_case,
    run_stream_benchmark,
)
from soapy_pwfs.bench.summary import machine_info, summarise
from soapy_pwfs.bench.timing import (
    MAX_ATTEMPTS,
    MAX_SPREAD,
    checked_timings,
    implausible,
    repeat_ms,
    spread,
)

__all__ = [
    "BAND_SETS",
    "FLOOR_MARGIN",
    "GAIN_UPDATE_CASES",
    "MAX_ATTEMPTS",
    "MAX_SPREAD",
    "NAMED_CASES",
    "NOMINAL_FRAME_S",
    "SAMPLINGS",
    "checked_timings",
    "elt_case",
    "fft_implementations",
    "floor_problem",
    "gain_probe_cost",
    "honest_floor",
    "implausible",
    "loop_case",
    "loop_overhead",
    "machine_info",
    "optimizer_update_cost",
    "repeat_ms",
    "run_benchmarks",
    "run_named_case",
    "run_stream_benchmark",
    "shipped_path",
    "spread",
    "stream_case",
    "summarise",
    "wfs_case",
]
