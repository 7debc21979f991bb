"""A sub-step's work that does not need its measurement, on two threads beside the loop."""

from __future__ import annotations

from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor

import numpy as np

from soapy_pwfs.loop.modal_telemetry import ModalTelemetry
from soapy_pwfs.physics.atmosphere import Atmosphere
from soapy_pwfs.physics.science import ScienceCamera


class SideWork:
    """A sub-step's work that does not need its measurement, on two threads beside the loop.

    One thread records the science image (the longest item); the other advances the
    atmosphere first (the next sub-step waits for it), then queues the residual for the
    true-mode projection and runs the per-band reconstructions for the telemetry. Each
    object is only ever touched from one thread, in order, so the results are those of
    a serial loop, bit for bit.

    Parameters
    ----------
    science : ScienceCamera
    atmosphere : Atmosphere
        Read at every sub-step the loop asks for.
    telemetry : ModalTelemetry
    """

    def __init__(
        self, science: ScienceCamera, atmosphere: Atmosphere, telemetry: ModalTelemetry
    ) -> None:
        self.science = science
        self.atmosphere = atmosphere
        self.telemetry = telemetry
        self._science_thread = ThreadPoolExecutor(max_workers=1)
        self._other_thread = ThreadPoolExecutor(max_workers=1)
        self._strehl: Future | None = None
        self._turbulence: Future | None = None
        self._telemetry: list[Future] = []

    def start(self, frame: int | None, residual: np.ndarray, advance_atmosphere: bool) -> None:
        """Start this sub-step's side work.

        Parameters
        ----------
        frame : int or None
            Loop frame whose science image (and true modes) ``residual`` gives; None for
            a sub-step that records no science image.
        residual : numpy.ndarray
            The sub-step's residual OPD, nm (never modified afterwards).
        advance_atmosphere : bool
            Read the atmosphere of the next sub-step.
        """
        self._strehl = (
            None if frame is None else self._science_thread.submit(self.science.record, residual)
        )
        self._turbulence = (
            self._other_thread.submit(_next_turbulence, self.atmosphere)
            if advance_atmosphere
            else None
        )
        if frame is not None and self.telemetry.truth is not None:
            self.submit_telemetry(self.telemetry.truth.add, frame, residual)

    def submit_telemetry(self, func: Callable, *args) -> None:
        """Run ``func(*args)`` after this frame's other side work.

        Nothing waits for telemetry before the end of the run (its inputs are never
        modified after submission): its errors surface at the next :meth:`finish`.
        """
        self._telemetry.append(self._other_thread.submit(func, *args))

    def finish(self) -> tuple[float | None, np.ndarray | None]:
        """Wait for this sub-step's Strehl and the next turbulence (None: not asked for)."""
        strehl = self._strehl.result() if self._strehl is not None else None
        turbulence = self._turbulence.result() if self._turbulence is not None else None
        self._check_telemetry()
        return strehl, turbulence

    def _check_telemetry(self, wait: bool = False) -> None:
        pending = []
        for future in self._telemetry:
            if wait or future.done():
                future.result()  # raises the telemetry's error, if any
            else:
                pending.append(future)
        self._telemetry = pending

    def shutdown(self, check: bool = True) -> None:
        """Let submitted work finish (an interrupted frame's, too) and stop the threads.

        ``check``: re-raise an error of the telemetry work (off while another error or
        an interruption is being handled, so that neither is replaced by it)."""
        if self.telemetry.truth is not None:
            self.submit_telemetry(self.telemetry.truth.flush)
        self._science_thread.shutdown(wait=True)
        self._other_thread.shutdown(wait=True)
        if check:
            self._check_telemetry(wait=True)


def _next_turbulence(atmosphere) -> np.ndarray:
    atmosphere.step()
    return atmosphere.opd_nm()
