"""Timing with checks: repeats, their spread, and measurements that cannot be right."""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

Report = Callable[[str], None]

#: Slowest / fastest repeat above which a set of repeats is not trusted.
MAX_SPREAD = 3.0

#: Measurements of a case before it is reported as unreliable.
MAX_ATTEMPTS = 4


def repeat_ms(func: Callable[[], object], repeats: int, clock=time.perf_counter) -> list[float]:
    """Milliseconds of ``repeats`` calls of ``func`` after one warm-up call."""
    func()
    times = []
    for _ in range(repeats):
        t0 = clock()
        func()
        times.append(1e3 * (clock() - t0))
    return times


def spread(times_ms: list[float]) -> float:
    """Slowest / fastest repeat (1 for perfectly steady timings)."""
    return max(times_ms) / max(min(times_ms), 1e-12)


def implausible(
    case_ms: list[float],
    floors_ms: dict[str, list[float]],
    contained: str | None,
    max_spread: float = MAX_SPREAD,
) -> str | None:
    """Why a measurement cannot be reported, or None when it is plausible.

    Parameters
    ----------
    case_ms : list of float
        Repeats of the case.
    floors_ms : dict
        Repeats of each floor timed beside it.
    contained : str, optional
        The floor whose work the case contains: the case cannot be faster than it.
    max_spread : float
        Largest accepted slowest / fastest ratio within one set of repeats.
    """
    for name, times in {"case": case_ms, **floors_ms}.items():
        if spread(times) > max_spread:
            return f"{name} repeats spread {spread(times):.1f}x > {max_spread:g}x"
    if contained is not None and min(case_ms) < min(floors_ms[contained]):
        return (
            f"case {min(case_ms):.3g} ms faster than the {contained} it contains "
            f"({min(floors_ms[contained]):.3g} ms)"
        )
    return None


def checked_timings(
    time_case: Callable[[], list[float]],
    time_floors: dict[str, Callable[[], list[float]]],
    contained: str | None = None,
    max_attempts: int = MAX_ATTEMPTS,
    max_spread: float = MAX_SPREAD,
    report: Report | None = None,
) -> dict:
    """Time a case and its floors, repeating while the result is implausible.

    Returns
    -------
    dict
        ``case`` and each floor: ``{"min_ms", "median_ms", "spread"}``; ``attempts``;
        ``unreliable``: None, or why the last attempt was still implausible.
    """
    report = report or (lambda line: None)
    for attempt in range(1, max_attempts + 1):
        case = time_case()
        floors = {name: timer() for name, timer in time_floors.items()}
        reason = implausible(case, floors, contained, max_spread)
        if reason is None:
            break
        report(f"  implausible timing ({reason}); measuring again ({attempt}/{max_attempts})")

    def stats(times: list[float]) -> dict:
        return {
            "min_ms": float(min(times)),
            "median_ms": float(np.median(times)),
            "spread": float(spread(times)),
        }

    return {
        "case": stats(case),
        **{name: stats(times) for name, times in floors.items()},
        "attempts": attempt,
        "unreliable": reason,
    }
