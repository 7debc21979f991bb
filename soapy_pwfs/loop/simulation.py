"""A closed-loop simulation: a plan built into components, run by the one loop."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np

from soapy_pwfs.assembly.build import Components, build
from soapy_pwfs.assembly.calibration import band_control_matrices
from soapy_pwfs.assembly.photon_stream import build_stream_parts
from soapy_pwfs.assembly.plan import Plan, resolve
from soapy_pwfs.config.schema import SimulationConfig
from soapy_pwfs.control.integrator import Integrator
from soapy_pwfs.loop.engine import run_loop
from soapy_pwfs.loop.gain_control import ModalGainControl, OpticalGainProbe
from soapy_pwfs.loop.modal_telemetry import ModalTelemetry
from soapy_pwfs.loop.photon_stream import PhotonStreamSource
from soapy_pwfs.loop.precision import StrehlPrecision, crossing_frames
from soapy_pwfs.loop.reconstruction import Reconstruction
from soapy_pwfs.loop.sources import FrameModelSource, FrameSource
from soapy_pwfs.runtime.telemetry import LoopResult
from soapy_pwfs.runtime.threads import single_threaded_blas

FrameCallback = Callable[[int, int, float], None]


class Simulation:
    """A closed-loop AO simulation built from a configuration.

    Parameters
    ----------
    config : SimulationConfig or Plan
        A configuration (resolved here: a ConfigError names a bad key before anything
        is built) or its plan.
    components : Components, optional
        Pre-built components (from :func:`soapy_pwfs.assembly.build.build`), e.g. to
        share a calibration between runs that differ only in seed.
    progress : callable, optional
        Called as ``progress(done, total)`` while calibrating.
    cache_dir : pathlib.Path, optional
        Cache of KL bases and interaction matrices; default the user cache.
    """

    def __init__(
        self,
        config: SimulationConfig | Plan,
        components: Components | None = None,
        progress: Callable[[int, int], None] | None = None,
        cache_dir: Path | None = None,
    ) -> None:
        if components is None:
            plan = config if isinstance(config, Plan) else resolve(config)
            with single_threaded_blas():
                components = build(plan, progress=progress, cache_dir=cache_dir)
        self.components = components
        self.plan = components.plan
        self.config = self.plan.config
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
            Loop frames (modulation cycles); default ``config.loop.frames``.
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
            result changes, as the telemetry never feeds the loop. The photon stream
            keeps none.
        """
        with single_threaded_blas():
            return self._run(frames, seed, on_frame, keep_residuals_at, modal_telemetry)

    def _run(self, frames, seed, on_frame, keep_residuals_at, modal_telemetry) -> LoopResult:
        c, cfg = self.components, self.config
        n_frames = int(frames if frames is not None else cfg.loop.frames)
        seed = cfg.seed if seed is None else seed
        ctl = cfg.control
        integrator = Integrator(c.dm.n_modes, ctl.gain, ctl.delay_frames, ctl.leak)
        reconstruction = Reconstruction(c, integrator, self.band_matrices)
        source = self._source(n_frames, seed)
        keep_modes = cfg.output.save_modal_telemetry if modal_telemetry is None else modal_telemetry
        keep_modes = keep_modes and isinstance(source, FrameModelSource)
        bands = self.band_matrices() if keep_modes else []
        telemetry = ModalTelemetry(c, n_frames, keep_modes, bands, reconstruction)
        gains = (
            ModalGainControl(c, integrator, reconstruction)
            if ctl.modal_gains == "optimized"
            else None
        )
        # Fixed gains: the budget's optical gains from the ideal probe around a few of
        # the analysed frames' residuals (a closed-loop regression of the measured on the
        # true modes reads the fed-back aliasing as a lower gain: docs/error_budget.md).
        probe_at = (
            budget_probe_frames(cfg.loop.burn_in_frames, n_frames)
            if (keep_modes and gains is None)
            else ()
        )
        precision = None
        if cfg.loop.strehl_precision > 0:
            batch = cfg.loop.precision_batch_frames or crossing_frames(
                cfg.telescope.diameter_m,
                [layer.wind_speed_m_s for layer in cfg.atmosphere.layers],
                cfg.loop.frame_rate_hz,
            )
            precision = StrehlPrecision(
                c.science, cfg.loop.burn_in_frames, batch, cfg.loop.strehl_precision
            )
        result = run_loop(
            c,
            source,
            n_frames,
            integrator,
            reconstruction,
            telemetry,
            on_frame,
            frozenset(keep_residuals_at) | frozenset(probe_at),
            gains,
            until=precision,
        )
        if precision is not None:
            result.precision = precision.summary()
        if probe_at:
            probe = OpticalGainProbe(c)
            for k in probe_at:
                if k in result.residual_snapshots:
                    result.budget_optical_gains = probe.measure(result.residual_snapshots[k])
                    if k not in keep_residuals_at:
                        del result.residual_snapshots[k]
        return result

    def _source(self, n_frames: int, seed: int) -> FrameSource:
        """The frame model, or the photon stream when ``frame_builder`` asks for it."""
        c = self.components
        if not self.plan.uses_stream:
            return FrameModelSource(c.sensor, c.atmosphere, np.random.default_rng([seed, 2]))
        # the one atmosphere, built to be read every plan.turbulence_step_s
        parts = build_stream_parts(c)
        return PhotonStreamSource(c, parts, n_frames, np.random.default_rng([seed, 3]))


#: Residuals the error budget's optical gains are probed around (fixed-gain runs).
BUDGET_PROBES = 3


def budget_probe_frames(burn_in: int, n_frames: int) -> tuple[int, ...]:
    """Frames after the burn-in (evenly spread, the last one included) whose residuals
    the ideal probe measures for the error budget; none when nothing follows it."""
    if n_frames <= burn_in:
        return ()
    frames = np.linspace(burn_in, n_frames - 1, BUDGET_PROBES + 1)[1:]
    return tuple(sorted({round(float(k)) for k in frames}))
