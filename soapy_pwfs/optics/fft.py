"""One FFT backend for the whole package: pyfftw plans with wisdom, or a scipy fallback.

Plans are made once per (shape, direction) and kept; they transform their own aligned
buffer in place and are *unnormalised* in both directions (the pyramid model divides
by the known constant once). FFTW wisdom goes in and out as bytes through a
:class:`WisdomStore` given by the caller (``soapy_pwfs.runtime.cache.WisdomFile`` keeps it on
disk so that FFTW_MEASURE planning is paid once per machine); this module reads and
writes no files.

Reproducibility: FFTW_MEASURE and FFTW_PATIENT time candidate algorithms, so two
processes (or two caches of wisdom) may pick different ones, whose results differ in
the last bits; a closed loop amplifies that (docs/reliability.md). FFTW_ESTIMATE
chooses by a fixed heuristic, but FFTW also lets wisdom of a more rigorous planner
override it. The ``estimate`` planner therefore never reads, writes or uses wisdom (the
process's wisdom is set aside while it plans), so it gives the same plans, and the same
numbers to the bit, whatever the cache holds.
"""

from __future__ import annotations

import logging
import os
import threading
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Literal, Protocol

import numpy as np

from soapy_pwfs.errors import ParameterError

try:  # pyfftw is a hard dependency, but a broken build must not make the package unusable
    import pyfftw

    HAVE_PYFFTW = True
except ImportError:  # pragma: no cover - exercised only on machines without pyfftw
    pyfftw = None
    HAVE_PYFFTW = False

import scipy.fft

log = logging.getLogger(__name__)

Precision = Literal["single", "double"]
_PLANNER_FLAGS = {"estimate": "FFTW_ESTIMATE", "measure": "FFTW_MEASURE", "patient": "FFTW_PATIENT"}
_wisdom_lock = threading.Lock()
#: Separates FFTW's three wisdom strings (double, single, long double) in the bytes
#: handed to a store; FFTW wisdom is printable text, so it never holds a NUL.
_WISDOM_SEPARATOR = b"\0"


class WisdomStore(Protocol):
    """Where FFTW wisdom bytes live between processes
    (e.g. ``soapy_pwfs.runtime.cache.WisdomFile``)."""

    def read(self) -> bytes | None:
        """The stored wisdom, or None."""

    def write(self, data: bytes) -> None:
        """Replace the stored wisdom (must not raise on a failed write)."""


def export_wisdom() -> bytes:
    """This process's FFTW wisdom (all precisions) as bytes."""
    return _WISDOM_SEPARATOR.join(pyfftw.export_wisdom())


def import_wisdom(data: bytes) -> bool:
    """Merge wisdom bytes of :func:`export_wisdom` into this process; False if not wisdom."""
    parts = tuple(data.split(_WISDOM_SEPARATOR))
    if len(parts) != 3 or not all(p == b"" or p.startswith(b"(fftw") for p in parts):
        return False
    with _wisdom_lock:
        pyfftw.import_wisdom(parts)
    return True


def default_threads() -> int:
    """FFT threads by default: every core this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


@dataclass
class InPlaceFFT:
    """A planned, unnormalised, in-place 2-D FFT over the last two axes of ``buffer``."""

    buffer: np.ndarray
    execute: Callable[[], None]


@dataclass
class FFTBackend:
    """Factory and cache of in-place batched 2-D FFT plans.

    Parameters
    ----------
    precision : {"single", "double"}
        complex64 (default, fast) or complex128 (validation).
    threads : int, optional
        FFT threads; default all available cores.
    planner : {"estimate", "measure", "patient"}
        FFTW planning effort; "measure" by default (PATIENT costs minutes per shape).
    use_pyfftw : bool
        False forces the scipy.fft fallback.
    wisdom : WisdomStore, optional
        Where FFTW wisdom is read from (once, here) and written to (after each new
        plan); None keeps wisdom in this process only.
    """

    precision: Precision = "single"
    threads: int | None = None
    planner: str = "measure"
    use_pyfftw: bool = True
    wisdom: WisdomStore | None = None
    _plans: dict = field(default_factory=dict, init=False, repr=False)

    def __post_init__(self) -> None:
        if self.precision not in ("single", "double"):
            raise ParameterError(
                "precision", f"must be 'single' or 'double' (got {self.precision!r})"
            )
        if self.planner not in _PLANNER_FLAGS:
            raise ParameterError(
                "planner", f"must be one of {sorted(_PLANNER_FLAGS)} (got {self.planner!r})"
            )
        if self.threads is None:
            self.threads = default_threads()
        if int(self.threads) < 1:
            raise ParameterError("threads", f"must be >= 1 (got {self.threads})")
        self.threads = int(self.threads)
        self.use_pyfftw = bool(self.use_pyfftw and HAVE_PYFFTW)
        if self.use_pyfftw and self.uses_wisdom:
            self._load_wisdom()

    @property
    def uses_wisdom(self) -> bool:
        """False for ``estimate``: its plans must not depend on what was measured before."""
        return self.planner != "estimate"

    @property
    def complex_dtype(self) -> type:
        """complex64 or complex128 according to ``precision``."""
        return np.complex64 if self.precision == "single" else np.complex128

    @property
    def real_dtype(self) -> type:
        """float32 or float64 according to ``precision``."""
        return np.float32 if self.precision == "single" else np.float64

    @property
    def name(self) -> str:
        """Short description for logs and benchmark records."""
        lib = "pyfftw" if self.use_pyfftw else "scipy.fft"
        return f"{lib}/{self.precision}/{self.threads} threads"

    def plan(
        self,
        shape: tuple[int, ...],
        forward: bool,
        axes: tuple[int, ...] = (-2, -1),
        on: InPlaceFFT | None = None,
    ) -> InPlaceFFT:
        """Return the cached in-place plan for ``shape`` (batch axes first).

        ``axes`` selects a 2-D transform (default) or 1-D transforms along one axis;
        ``on`` makes the plan transform the buffer of another plan (two stages of
        one algorithm sharing memory).
        """
        key = (
            tuple(int(s) for s in shape),
            bool(forward),
            tuple(axes),
            None if on is None else id(on.buffer),
        )
        cached = self._plans.get(key)
        if cached is not None:
            return cached
        made = self._make_plan(key[0], forward, tuple(axes), None if on is None else on.buffer)
        self._plans[key] = made
        return made

    def plan_on_array(
        self, array: np.ndarray, forward: bool, axes: tuple[int, ...] = (-2, -1)
    ) -> InPlaceFFT:
        """An uncached in-place plan on a given (aligned, contiguous) array or view."""
        return self._make_plan(array.shape, forward, tuple(axes), array)

    def aligned_zeros(self, shape: tuple[int, ...]) -> np.ndarray:
        """Zeroed complex array aligned for SIMD FFTs (a plain array without pyfftw)."""
        if self.use_pyfftw:
            out = pyfftw.empty_aligned(shape, dtype=self.complex_dtype)
            out[...] = 0
            return out
        return np.zeros(shape, dtype=self.complex_dtype)

    def _make_plan(
        self,
        shape: tuple[int, ...],
        forward: bool,
        axes: tuple[int, ...],
        buffer: np.ndarray | None = None,
    ) -> InPlaceFFT:
        dtype = self.complex_dtype
        if self.use_pyfftw:
            if buffer is None:
                buffer = pyfftw.empty_aligned(shape, dtype=dtype)
                buffer[...] = 0
            saved = buffer.copy()  # planning with FFTW_MEASURE overwrites the buffer
            fftw = self._new_fftw(buffer, axes, forward)
            buffer[...] = saved
            if self.uses_wisdom:
                self._save_wisdom()
            # execute() skips the 1/N scaling that __call__ would apply to inverse FFTs.
            return InPlaceFFT(buffer, fftw.execute)
        if buffer is None:
            buffer = np.zeros(shape, dtype=dtype)
        workers = self.threads
        transform = scipy.fft.fftn if forward else scipy.fft.ifftn
        # norm="backward" leaves the forward transform unscaled, "forward" the inverse.
        norm = "backward" if forward else "forward"

        def execute() -> None:
            buffer[...] = transform(buffer, axes=axes, norm=norm, workers=workers, overwrite_x=True)

        return InPlaceFFT(buffer, execute)

    def _new_fftw(self, buffer: np.ndarray, axes: tuple[int, ...], forward: bool):
        def make():
            return pyfftw.FFTW(
                buffer,
                buffer,
                axes=axes,
                direction="FFTW_FORWARD" if forward else "FFTW_BACKWARD",
                flags=(_PLANNER_FLAGS[self.planner], "FFTW_DESTROY_INPUT"),
                threads=self.threads,
            )

        if self.uses_wisdom:
            return make()
        # FFTW_ESTIMATE would take a measured plan from the process's wisdom: plan
        # without it, then give it back to the backends that measure.
        with _wisdom_lock:
            kept = pyfftw.export_wisdom()
            pyfftw.forget_wisdom()
            try:
                return make()
            finally:
                pyfftw.import_wisdom(kept)

    def _load_wisdom(self) -> None:
        data = self.wisdom.read() if self.wisdom is not None else None
        if data and not import_wisdom(data):
            log.debug("ignoring damaged FFTW wisdom from %r", self.wisdom)

    def _save_wisdom(self) -> None:
        if self.wisdom is not None:
            with _wisdom_lock:
                data = export_wisdom()
            self.wisdom.write(data)
