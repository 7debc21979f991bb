"""The one closed loop: atmosphere -> DM -> WFS -> reconstructor -> integrator -> science.

Time runs in sub-steps of the modulation cycle (one per loop frame for the frame
model, ``frame_builder.n_substeps`` for the photon stream). Sub-step ``j``:

1. the residual is the atmosphere's OPD (nm) at ``j`` minus the DM shape applied then;
2. the frame source senses it (:meth:`FrameSource.sense`); once its optics are done the
   side work starts on two threads: the science image (first sub-step of each frame),
   the next sub-step's turbulence and the true-mode telemetry;
3. when the source returns a measurement, the control matrix (or the on-line
   optical-gain compensation) gives a modal estimate (nm RMS) and the integrator its
   command, which reaches the DM at the measurement's due sub-step;
4. commands due at the next sub-step are applied (the next DM shape is computed while
   the side work ends), and the loop waits for the side work.

Each object is touched from one thread only, in order, so the results are those of a
serial loop, bit for bit.
"""

from __future__ import annotations

import functools
import math
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from soapy_pwfs.assembly.build import Components
from soapy_pwfs.control.integrator import Integrator
from soapy_pwfs.loop.gain_control import ModalGainControl
from soapy_pwfs.loop.modal_telemetry import ModalTelemetry
from soapy_pwfs.loop.reconstruction import Reconstruction
from soapy_pwfs.loop.side_work import SideWork
from soapy_pwfs.loop.sources import FrameSource
from soapy_pwfs.runtime import stop_requests
from soapy_pwfs.runtime.telemetry import LoopResult


@dataclass
class _Schedule:
    """Commands waiting for their sub-step, and when each measurement's reached the DM."""

    pending: deque = field(default_factory=deque)  # (due sub-step, measurement, commands)
    applied: list[int | None] = field(default_factory=list)

    def add(self, due: int, commands: np.ndarray) -> None:
        self.pending.append((due, len(self.applied), commands))
        self.applied.append(None)

    def due(self, substep: int) -> np.ndarray | None:
        """The newest commands due at or before ``substep`` (None: the DM holds)."""
        commands = None
        while self.pending and self.pending[0][0] <= substep:
            _, index, commands = self.pending.popleft()
            self.applied[index] = substep
        return commands


def run_loop(
    components: Components,
    source: FrameSource,
    n_frames: int,
    integrator: Integrator,
    reconstruction: Reconstruction,
    telemetry: ModalTelemetry,
    on_frame=None,
    keep_residuals_at: frozenset[int] = frozenset(),
    gains: ModalGainControl | None = None,
    until: Callable[[int], bool] | None = None,
) -> LoopResult:
    """Run ``n_frames`` loop frames (modulation cycles) with ``source``'s measurements.

    ``gains``: the optimised modal gains (``control.modal_gains: optimized``), fed each
    measurement before the integrator steps; its dither probe, if any, is added to the
    commands sent to the DM (not to the integrator's state).

    ``until(k)``, asked after each frame ``k``, ends the run when True (a precision
    reached: :mod:`soapy_pwfs.loop.precision`); the result holds the frames done.

    A KeyboardInterrupt ends the loop after the sub-step in progress: the finished
    frames are returned, flagged ``interrupted``.
    """
    c = components
    dither = None if gains is None else gains.dither
    n_sub = source.n_substeps
    total = n_frames * n_sub
    side = SideWork(c.science, source.atmosphere, telemetry)
    schedule = _Schedule()
    c.science.reset()
    snapshots: dict[int, np.ndarray] = {}
    last_frames = source.initial_frames
    done = empty = measured = 0
    interrupted = False
    strehl = math.nan
    start = time.perf_counter()
    try:
        mirror = c.dm.opd_nm(integrator.commands)
        turbulence = source.atmosphere.opd_nm()
        for k in range(n_frames):
            stop_requests.honour()  # a stop whose KeyboardInterrupt a callback dropped
            for s in range(n_sub):
                j = k * n_sub + s
                last = j + 1 == total
                residual = turbulence - mirror
                if s == 0 and k in keep_residuals_at:
                    snapshots[k] = residual.copy()
                advance = not last and (source.turbulence_every_substep or s + 1 == n_sub)
                start_side = functools.partial(side.start, k if s == 0 else None, residual, advance)
                measurement = source.sense(residual, j, start_side)
                if measurement is not None:
                    last_frames = measurement.frames
                    empty += not np.any(measurement.frames)  # zero slopes: command held
                    estimate = reconstruction.estimate(measurement.slopes, integrator.commands)
                    telemetry.record(measured, estimate, measurement.slopes, side.submit_telemetry)
                    if gains is not None:
                        on_dm = integrator.commands
                        if dither is not None:  # the frame model: frame = measurement
                            on_dm = on_dm + dither.signal(measured)
                        gains.before_step(measured, estimate, on_dm, residual)
                    commands = integrator.step(estimate)
                    if dither is not None:  # applied from the next frame on
                        commands = commands + dither.signal(measured + 1)
                    schedule.add(measurement.due_substep, commands)
                    measured += 1
                commands = None if last else schedule.due(j + 1)
                if commands is not None:  # while the side work ends
                    mirror = c.dm.opd_nm(commands)
                frame_strehl, next_turbulence = side.finish()
                if frame_strehl is not None:
                    strehl = frame_strehl
                if next_turbulence is not None:
                    turbulence = next_turbulence
            done = k + 1
            if on_frame is not None:
                on_frame(k, n_frames, strehl)
            if until is not None and until(k):
                break
    except KeyboardInterrupt:
        # Finished frames are kept: the caller writes what was done.
        interrupted = True
    except BaseException:
        side.shutdown(check=False)  # the loop's own error is the one to report
        raise
    side.shutdown(check=not interrupted)
    elapsed = time.perf_counter() - start
    stream_telemetry = source.finish(done, schedule.applied)
    return LoopResult(
        strehl=np.array(c.science.strehl_history),
        residual_rms_nm=np.array(c.science.rms_history),
        long_exposure_strehl=c.science.long_exposure_strehl,
        long_exposure_psf=c.science.long_exposure_psf,
        residual_snapshots=snapshots,
        seconds_per_frame=elapsed / max(done, 1),
        last_frames=np.asarray(last_frames),
        timings_s=dict(c.timings_s),
        interrupted=interrupted,
        empty_frames=int(empty),
        stream_telemetry=stream_telemetry,
        modal_gain_updates=None if gains is None else gains.telemetry(),
        # modal telemetry is per loop frame (the frame model: one measurement each)
        **telemetry.arrays(done),
    )
