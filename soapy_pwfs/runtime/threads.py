"""Keep BLAS threads from fighting the FFT threads.

The loop's matrix products are small (500 x 5000); OpenBLAS threads that spin after
each product steal the cores FFTW needs next. Measured on a 2-core machine: 36.6 ms
per closed-loop frame with threaded BLAS, 19.5 ms with one BLAS thread (paper
config). The limit applies only inside the ``with`` block.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator


@contextlib.contextmanager
def single_threaded_blas() -> Iterator[None]:
    """Limit BLAS to one thread inside the block (no-op without threadpoolctl)."""
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:  # pragma: no cover - threadpoolctl is a dependency
        yield
        return
    with threadpool_limits(limits=1, user_api="blas"):
        yield
