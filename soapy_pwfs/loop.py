"""The closed loop: atmosphere -> DM -> WFS -> reconstructor -> integrator -> science.

One frame ``k``:

1. the residual is the atmosphere's OPD (nm) minus the DM shape applied at frame ``k``;
2. the sensor measures the residual and returns slopes (:meth:`PyramidSensor.measure`);
3. the science camera records the residual (Strehl at 1.65 um);
4. the control matrix gives a modal estimate (nm RMS); the integrator schedules it
   for frame ``k + delay_frames``;
5. the atmosphere advances and, with the new DM shape, gives the next residual.

Steps 3, 5 (the atmosphere) and the modal telemetry do not depend on the measurement:
they run on two side threads (:class:`_SideWork`) while the sensor detects and the
loop reconstructs, and the next DM shape is computed before the loop waits for them.
The work and its order on each object are those of a serial loop, so the results are
bit-identical to it; only the true-mode telemetry, projected in blocks of
``TRUE_MODE_BLOCK_FRAMES`` frames, differs from a per-frame projection by float32
rounding (it is recorded, never fed back).
"""

from __future__ import annotations

import functools
import time
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path

import numpy as np

from soapy_pwfs.build import Components, build
from soapy_pwfs.calibration import band_control_matrices, gain_compensation
from soapy_pwfs.config.schema import SimulationConfig
from soapy_pwfs.control.integrator import Integrator
from soapy_pwfs.stream.builders import uses_stream
from soapy_pwfs.stream.loop import run_stream
from soapy_pwfs.telemetry import LoopResult
from soapy_pwfs.threads import single_threaded_blas

__all__ = ["FrameCallback", "LoopResult", "Simulation"]

FrameCallback = Callable[[int, int, float], None]

#: Frames whose residuals are projected on the modes together, for the true-mode
#: telemetry: one pass over the (modes x pixels) matrix per block instead of one per
#: frame, its largest cost. Above 1, the matrix-matrix product rounds in another order
#: than frame-by-frame products (float32 last bits of ``true_modes_nm``, never fed
#: back into the loop); 1 projects each frame alone.
TRUE_MODE_BLOCK_FRAMES = 32


class Simulation:
    """A closed-loop AO simulation built from a configuration.

    Parameters
    ----------
    config : SimulationConfig
    components : Components, optional
        Pre-built components (from :func:`soapy_pwfs.build.build`), e.g. to share a
        calibration between runs that differ only in seed.
    progress : callable, optional
        Called as ``progress(done, total)`` while calibrating.
    """

    def __init__(
        self,
        config: SimulationConfig,
        components: Components | None = None,
        progress: Callable[[int, int], None] | None = None,
        cache_dir: Path | None = None,
    ) -> None:
        self.config = config
        if components is None:
            with single_threaded_blas():
                components = build(config, progress=progress, cache_dir=cache_dir)
        self.components = components
        self._band_matrices: list[tuple[slice, np.ndarray]] | None = None

    def band_matrices(self) -> list[tuple[slice, np.ndarray]]:
        """Each band's own pseudo-inverse (:func:`band_control_matrices`), made once."""
        if self._band_matrices is None:
            self._band_matrices = band_control_matrices(self.components)
        return self._band_matrices

    def run(
        self,
        frames: int | None = None,
        seed: int | None = None,
        on_frame: FrameCallback | None = None,
        keep_residuals_at: tuple[int, ...] = (),
        modal_telemetry: bool | None = None,
    ) -> LoopResult:
        """Run the closed loop.

        Parameters
        ----------
        frames : int, optional
            Default ``config.loop.frames``.
        seed : int, optional
            Photon-noise seed; default ``config.seed``. The atmosphere's seed is fixed
            at build time from ``config.seed``.
        on_frame : callable, optional
            ``on_frame(k, frames, strehl)`` after each frame (progress bars).
        keep_residuals_at : tuple of int
            Frames whose residual OPD is kept in ``LoopResult.residual_snapshots``.
        modal_telemetry : bool, optional
            Compute the per-frame modal telemetry (true, measured and per-band modes);
            default ``config.output.save_modal_telemetry``. A caller that never reads
            it (a sweep point) saves ~4 % per frame at 160 phase px; nothing else in the
            result changes, as the telemetry never feeds the loop.
        """
        with single_threaded_blas():
            if uses_stream(self.config):
                # Photon-stream frame builders run their own loop; the frame model below
                # stays as it is.
                return run_stream(self.components, self.config, frames, seed, on_frame)
            return self._run(frames, seed, on_frame, set(keep_residuals_at), modal_telemetry)

    def _run(
        self,
        frames: int | None,
        seed: int | None,
        on_frame: FrameCallback | None,
        keep_residuals_at: set[int] = frozenset(),
        modal_telemetry: bool | None = None,
    ) -> LoopResult:
        c, cfg = self.components, self.config
        n_frames = int(frames if frames is not None else cfg.loop.frames)
        rng = np.random.default_rng([cfg.seed if seed is None else seed, 2])
        ctl = cfg.control
        integrator = Integrator(c.dm.n_modes, ctl.gain, ctl.delay_frames, ctl.leak)
        reconstruction = _Reconstruction(c, integrator, self.band_matrices)
        keep_modes = cfg.output.save_modal_telemetry if modal_telemetry is None else modal_telemetry
        bands = self.band_matrices() if keep_modes else []
        telemetry = _ModalTelemetry(c, n_frames, keep_modes, bands, reconstruction)
        side = _SideWork(c, telemetry)
        c.science.reset()
        snapshots: dict[int, np.ndarray] = {}
        frames_out = None
        done = empty = 0
        interrupted = False
        start = time.perf_counter()
        try:
            residual = c.atmosphere.opd_nm() - c.dm.opd_nm(integrator.commands)
            for k in range(n_frames):
                if k in keep_residuals_at:
                    snapshots[k] = residual.copy()
                last = k + 1 == n_frames
                start_side = functools.partial(side.start, k, residual, not last)
                frames_out, slopes = c.sensor.measure(residual, rng, after_optics=start_side)
                empty += not np.any(frames_out)  # no counts: zero slopes, command held
                estimate = reconstruction.estimate(slopes, integrator.commands)
                telemetry.record(k, estimate, slopes, side)
                commands = integrator.step(estimate)
                mirror = None if last else c.dm.opd_nm(commands)  # while the side work ends
                strehl, turbulence = side.finish(k)
                if not last:
                    residual = turbulence - mirror
                done = k + 1
                if on_frame is not None:
                    on_frame(k, n_frames, strehl)
        except KeyboardInterrupt:
            # Finished frames are kept: the caller writes what was done.
            interrupted = True
        except BaseException:
            side.shutdown(check=False)  # the loop's own error is the one to report
            raise
        side.shutdown(check=not interrupted)
        elapsed = time.perf_counter() - start
        return LoopResult(
            strehl=np.array(c.science.strehl_history),
            residual_rms_nm=np.array(c.science.rms_history),
            long_exposure_strehl=c.science.long_exposure_strehl,
            long_exposure_psf=c.science.long_exposure_psf,
            residual_snapshots=snapshots,
            seconds_per_frame=elapsed / max(done, 1),
            last_frames=np.asarray(frames_out),
            timings_s=dict(c.timings_s),
            interrupted=interrupted,
            empty_frames=int(empty),
            **telemetry.arrays(done),
        )


class _Reconstruction:
    """Slopes -> modal estimate (nm RMS): the control matrix, or the on-line
    optical-gain compensation when the configuration asks for it (issue 13)."""

    def __init__(
        self,
        components: Components,
        integrator: Integrator,
        band_matrices: Callable[[], list[tuple[slice, np.ndarray]]],
    ) -> None:
        # float32 halves the matrix-vector product; slopes carry ~1e-4 photon noise.
        self.matrix = components.control.matrix.astype(np.float32)
        self.compensation = None
        if components.config.control.optical_gain_compensation != "none":
            # the simulation's per-band pseudo-inverses: made once, shared with the
            # per-band telemetry (one band: none, the compensation makes its own)
            shared = [matrix for _, matrix in band_matrices()] or None
            self.compensation = gain_compensation(components, shared)
        self.integrator = integrator
        self._applied = integrator.commands  # the previous frame's (DM steps for the gains)
        #: (bands, modes) this frame's per-band estimates, when the compensation made them
        self.band_modes: np.ndarray | None = None

    def estimate(self, slopes: np.ndarray, commands: np.ndarray) -> np.ndarray:
        """Modal estimate of one frame's slopes; ``commands``: those applied this frame."""
        compensation = self.compensation
        if compensation is not None:
            self.band_modes = compensation.update(slopes, commands - self._applied)
            self._applied = commands
            if compensation.mode == "reconstructor":
                return compensation.reconstruct(slopes)
            self.integrator.modal_gain = compensation.integrator_gain_factor()
        return self.matrix @ slopes.astype(self.matrix.dtype)


class _ModalTelemetry:
    """Per-frame modal telemetry: true and measured modes, each band's own
    reconstruction, on-line optical gains (each kept only when it applies)."""

    def __init__(
        self,
        components: Components,
        n_frames: int,
        keep_modes: bool,
        band_matrices: list[tuple[slice, np.ndarray]],
        reconstruction: _Reconstruction,
    ) -> None:
        n_modes = components.dm.n_modes
        self.keep_modes = keep_modes
        self.true_modes = np.zeros((n_frames, n_modes), np.float32) if keep_modes else None
        self.truth = (
            _BlockProjection(components.dm, self.true_modes, TRUE_MODE_BLOCK_FRAMES)
            if keep_modes
            else None
        )
        self.measured = np.zeros((n_frames, n_modes), np.float32) if keep_modes else None
        # Per-band reconstructions give per-wavelength optical gains; only when the
        # scheme keeps the bands apart.
        self.band_matrices = band_matrices
        self.band_measured = (
            np.zeros((n_frames, len(self.band_matrices), n_modes), np.float32)
            if self.band_matrices
            else None
        )
        self.reconstruction = reconstruction
        self.compensation = reconstruction.compensation
        self.gains = (
            np.zeros((n_frames, len(self.compensation.rows), n_modes), np.float32)
            if self.compensation is not None
            else None
        )

    def record(self, k: int, estimate: np.ndarray, slopes: np.ndarray, side: _SideWork) -> None:
        """Keep frame ``k``'s estimates (the band reconstructions on a side thread)."""
        if self.gains is not None:
            self.gains[k] = self.compensation.gains
        if self.keep_modes:
            self.measured[k] = estimate
        if self.band_matrices:
            if self.reconstruction.band_modes is not None:
                # the compensation's band estimates are the same products, made already
                self.band_measured[k] = self.reconstruction.band_modes
            else:
                side.submit_telemetry(self._record_bands, k, slopes)

    def _record_bands(self, k: int, slopes: np.ndarray) -> None:
        for b, (rows, matrix) in enumerate(self.band_matrices):
            self.band_measured[k, b] = matrix @ slopes[rows].astype(np.float32)

    def arrays(self, done: int) -> dict[str, np.ndarray | None]:
        """The ``LoopResult`` fields of the first ``done`` frames."""

        def first(a: np.ndarray | None) -> np.ndarray | None:
            return None if a is None else a[:done]

        return {
            "true_modes_nm": first(self.true_modes),
            "measured_modes_nm": first(self.measured),
            "band_measured_modes_nm": first(self.band_measured),
            "estimated_optical_gains": first(self.gains),
        }


class _BlockProjection:
    """True modes of the residuals, projected in blocks of frames into ``out`` rows."""

    def __init__(self, dm, out: np.ndarray, block_frames: int) -> None:
        self.dm = dm
        self.out = out
        n = dm.pupil.shape[0]
        self.block_frames = max(1, int(block_frames))
        # float32, as ModalDM.project reads its input
        self._stack = (
            np.empty((self.block_frames, n, n), np.float32) if self.block_frames > 1 else None
        )
        self._first = 0
        self._count = 0

    def add(self, k: int, residual: np.ndarray) -> None:
        """Queue frame ``k``'s residual (frames arrive in order)."""
        if self._stack is None:
            self.out[k] = self.dm.project(residual)
            return
        if self._count == 0:
            self._first = k
        self._stack[self._count] = residual
        self._count += 1
        if self._count == len(self._stack):
            self.flush()

    def flush(self) -> None:
        """Project the queued residuals."""
        if self._count:
            rows = slice(self._first, self._first + self._count)
            self.out[rows] = self.dm.project(self._stack[: self._count])
            self._count = 0


class _SideWork:
    """A frame's work that does not need its measurement, on two threads beside the loop.

    One thread records the science image (the longest item); the other advances the
    atmosphere first (the next frame waits for it), then queues the residual for the
    true-mode projection and runs the per-band reconstructions for the telemetry. Each
    object is only ever touched from one thread, in frame order.
    """

    def __init__(self, components: Components, telemetry: _ModalTelemetry) -> None:
        self.components = components
        self.telemetry = telemetry
        self._science_thread = ThreadPoolExecutor(max_workers=1)
        self._other_thread = ThreadPoolExecutor(max_workers=1)
        self._strehl: Future | None = None
        self._turbulence: Future | None = None
        self._telemetry: list[Future] = []

    def start(self, k: int, residual: np.ndarray, advance_atmosphere: bool) -> None:
        """Start frame ``k``'s science image, next turbulence and true modes."""
        c = self.components
        self._strehl = self._science_thread.submit(c.science.record, residual)
        self._turbulence = (
            self._other_thread.submit(_next_turbulence, c.atmosphere)
            if advance_atmosphere
            else None
        )
        if self.telemetry.truth is not None:
            self.submit_telemetry(self.telemetry.truth.add, k, residual)

    def submit_telemetry(self, func: Callable, *args) -> None:
        """Run ``func(*args)`` after this frame's other side work.

        Nothing waits for telemetry before the end of the run (its inputs are never
        modified after submission): its errors surface at the next :meth:`finish`.
        """
        self._telemetry.append(self._other_thread.submit(func, *args))

    def finish(self, k: int) -> tuple[float, np.ndarray | None]:
        """Wait for frame ``k``'s science image and the next turbulence; return them."""
        strehl = self._strehl.result()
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
