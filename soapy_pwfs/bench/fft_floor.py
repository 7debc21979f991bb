"""An honest FFT floor: the fastest way this machine has to do a frame's transforms.

The floor of a WFS frame is the time of the inverse 2-D transforms its modulation points
need (one per point, ``fft_size`` squared), done by the fastest FFT available here:
pyfftw batched plans at one thread and at every core, the same transforms spread over
single-threaded worker plans as the propagation itself runs them, one transform per
plan, scipy.fft with its workers, numpy. Each is timed in the same run; the floor is the
fastest, and the result names it.

A floor is checked both ways. The frame cannot be faster than the transforms it
contains (:func:`~soapy_pwfs.bench.timing.checked_timings`), and the floor cannot cost
more per transform than the case's own transforms do: a floor slower than that says the
implementation was disturbed (an Intel VM once took 2 ms per 176^2 transform in a
multi-threaded plan, against 0.1 ms in the frame's own single-threaded ones), and it is
measured again.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from soapy_pwfs.bench.timing import MAX_ATTEMPTS, Report, repeat_ms
from soapy_pwfs.optics.fft import HAVE_PYFFTW, FFTBackend

#: A floor may cost at most this many times the case's own transforms, per 2-D transform.
FLOOR_MARGIN = 1.5


def floor_problem(
    floor_ms: float, n_floor_transforms: int, own_ms: float | None, own_transforms: float | None
) -> str | None:
    """Why a floor cannot be right, or None.

    Parameters
    ----------
    floor_ms : float
        The floor's time for ``n_floor_transforms`` 2-D transforms.
    own_ms, own_transforms : float or None
        The case's own FFT time and the 2-D transforms it amounts to (1-D transforms of
        length ``n`` / ``2 n``); None when the case has no separate FFT stage.
    """
    if own_ms is None or not own_transforms:
        return None
    per_floor = floor_ms / n_floor_transforms
    per_own = own_ms / own_transforms
    if per_floor > FLOOR_MARGIN * per_own:
        return (
            f"floor {per_floor * 1e3:.3g} us per transform, more than {FLOOR_MARGIN:g} x "
            f"the case's own {per_own * 1e3:.3g} us"
        )
    return None


def fft_implementations(
    size: int, n_transforms: int, per_chunk: int, precision: str, workers: int | None = None
) -> dict[str, Callable[[], None]]:
    """Callables doing ``n_transforms`` inverse ``size`` x ``size`` transforms each.

    ``per_chunk``: transforms per batched call (the propagation's chunk); ``workers``:
    threads of the multi-threaded variants (default every core).
    """
    workers = workers or os.cpu_count() or 1
    n_chunks = -(-n_transforms // per_chunk)
    dtype = np.complex64 if precision == "single" else np.complex128
    out: dict[str, Callable[[], None]] = {}
    if HAVE_PYFFTW:
        for name, threads in (("pyfftw_batched_all_threads", workers), ("pyfftw_batched_1", 1)):
            plan = FFTBackend(precision, threads).plan((per_chunk, size, size), forward=False)
            out[name] = _repeat(plan.execute, n_chunks)
        single = FFTBackend(precision, 1).plan((1, size, size), forward=False)
        out["pyfftw_one_per_plan"] = _repeat(single.execute, n_transforms)
        out["pyfftw_worker_plans"] = _worker_plans(size, per_chunk, n_chunks, precision, workers)
    try:
        import scipy.fft

        buffer = np.zeros((per_chunk, size, size), dtype)
        for name, count in (("scipy_fft_workers", workers), ("scipy_fft_1", 1)):
            out[name] = _repeat(
                lambda count=count: scipy.fft.ifft2(buffer, workers=count, overwrite_x=True),
                n_chunks,
            )
    except ImportError:  # pragma: no cover - scipy is a dependency
        pass
    numpy_buffer = np.zeros((per_chunk, size, size), dtype)
    out["numpy_fft"] = _repeat(lambda: np.fft.ifft2(numpy_buffer), n_chunks)
    return out


def _repeat(func: Callable[[], object], count: int) -> Callable[[], None]:
    def run() -> None:
        for _ in range(count):
            func()

    return run


def _worker_plans(
    size: int, per_chunk: int, n_chunks: int, precision: str, workers: int
) -> Callable[[], None]:
    """The chunks spread over single-threaded plans on worker threads (as the
    propagation runs its transforms)."""
    plans = [
        FFTBackend(precision, 1).plan((per_chunk, size, size), forward=False)
        for _ in range(workers)
    ]
    pool = ThreadPoolExecutor(max_workers=workers)

    def run() -> None:
        futures = [
            pool.submit(_repeat(plan.execute, len(range(i, n_chunks, workers))))
            for i, plan in enumerate(plans)
        ]
        for future in futures:
            future.result()

    return run


def honest_floor(
    implementations: dict[str, Callable[[], None]],
    repeats: int,
    n_transforms: int,
    own_ms: Callable[[], float] | None = None,
    own_transforms: float | None = None,
    max_attempts: int = MAX_ATTEMPTS,
    time_ms: Callable[[Callable[[], None], int], list[float]] = repeat_ms,
    report: Report | None = None,
) -> dict:
    """The fastest implementation's time, measured again while it cannot be right.

    Parameters
    ----------
    implementations : dict
        Name -> callable doing the ``n_transforms`` transforms.
    repeats : int
        Timed calls of each (the minimum counts).
    n_transforms : int
        2-D transforms one call does.
    own_ms : callable, optional
        ``() -> ms`` of the case's own FFT stage, measured beside the floor.
    own_transforms : float, optional
        The 2-D transforms the own stage amounts to.
    time_ms : callable
        ``time_ms(func, repeats) -> list of ms`` (injected by the tests).

    Returns
    -------
    dict
        ``floor_ms``, ``implementation`` (the fastest), ``per_implementation_ms``,
        ``own_fft_ms``, ``attempts``, ``unreliable`` (None, or why the last attempt was
        still not plausible).
    """
    report = report or (lambda line: None)
    for attempt in range(1, max_attempts + 1):
        times = {name: min(time_ms(func, repeats)) for name, func in implementations.items()}
        fastest = min(times, key=times.get)
        own = own_ms() if own_ms is not None else None
        problem = floor_problem(times[fastest], n_transforms, own, own_transforms)
        if problem is None:
            break
        report(f"  implausible floor ({problem}); measuring again ({attempt}/{max_attempts})")
    return {
        "floor_ms": times[fastest],
        "implementation": fastest,
        "per_implementation_ms": {k: round(v, 4) for k, v in sorted(times.items())},
        "own_fft_ms": own,
        "attempts": attempt,
        "unreliable": problem,
    }
