"""The closed loop on the MKID photon stream (any frame builder but the frame model).

Time runs in sub-steps of the modulation cycle (``frame_builder.n_substeps`` per
``1 / loop.frame_rate_hz``). Sub-step ``j`` (start ``t_j = j dt``):

1. DM commands due at or before ``t_j`` are applied (the DM changes only here);
2. the atmosphere is read at ``t_j`` (every sub-step, or every cycle with
   ``turbulence_update: cycle``); the residual is atmosphere minus DM;
3. at the first sub-step of each cycle the science camera records the residual, so
   Strehl is sampled once per cycle whatever the frame builder;
4. the sub-step's pupil images (only its modulation points) times the photons of
   ``dt`` give the mean photons per band and pixel; the MKID stream draws, dates,
   dead-times and energy-sorts them in chunks;
5. the frame builder takes the events; when it finishes a frame (at most one per
   sub-step) the reconstructor and the integrator run, and the new command is
   scheduled for the first sub-step boundary at or after
   ``t_end + latency_us`` (never before ``t_{j+1}``).

With ``fixed_exposure``, zero latency and ``delay_frames = 1`` this is the frame
loop's schedule: a frame integrates one cycle and its command acts from the start of
the next one.
"""

from __future__ import annotations

import math
import time
from collections import deque

import numpy as np

from soapy_pwfs.atmosphere import Atmosphere
from soapy_pwfs.build import build_atmosphere
from soapy_pwfs.config.schema import SimulationConfig
from soapy_pwfs.control.integrator import Integrator
from soapy_pwfs.detectors.mkid import PhotonStream
from soapy_pwfs.optics.submodulation import SubModulatedPyramid
from soapy_pwfs.stream.builders import make_frame_builder
from soapy_pwfs.stream.photon_table import PhotonTableWriter
from soapy_pwfs.telemetry import LoopResult


def stream_atmosphere(config: SimulationConfig, n_phase: int, step_s: float) -> Atmosphere:
    """The run's atmosphere (same seed as the frame loop's) read every ``step_s``.

    The screens depend only on the seed and the wind, so at ``t = k T`` this
    atmosphere is the frame loop's atmosphere at frame ``k``.
    """
    return build_atmosphere(config, n_phase, step_s)


def run_stream(components, config: SimulationConfig, frames, seed, on_frame):
    """Run the photon-stream loop; returns a :class:`~soapy_pwfs.telemetry.LoopResult`.

    ``frames`` counts modulation cycles (default ``loop.frames``).
    """
    c = components
    fb = config.frame_builder
    n_cycles = int(frames if frames is not None else config.loop.frames)
    n_sub = fb.n_substeps
    cycle_s = 1.0 / config.loop.frame_rate_hz
    sub_s = cycle_s / n_sub
    rng = np.random.default_rng([config.seed if seed is None else seed, 3])
    optics = SubModulatedPyramid(c.pyramid, n_sub, config.numerics.kernels)
    stream = PhotonStream(c.detector, fb.sample_period_us * 1e-6, fb.chunk_photons)
    shape, n_bands = c.detector.shape, c.detector.n_output_bands
    builder = make_frame_builder(config, shape, n_bands)
    per_substep = fb.turbulence_update == "substep"
    atmosphere = stream_atmosphere(
        config, c.pyramid.geometry.n_phase, sub_s if per_substep else cycle_s
    )
    integrator = Integrator(
        c.dm.n_modes, config.control.gain, config.control.delay_frames, config.control.leak
    )
    cm = c.control.matrix.astype(np.float32)
    photons_per_substep = c.photons_per_band[:, None, None] / n_sub
    latency_substeps = fb.latency_us * 1e-6 / sub_s
    writer = None
    if fb.photon_table_path is not None:
        writer = PhotonTableWriter(
            fb.photon_table_path,
            {
                "sample_period_s": fb.sample_period_us * 1e-6,
                "dead_time_s": c.detector.dead_time_s,
                "band_centres_nm": c.detector.band_wavelengths_nm,
                "band_edges_nm": c.detector.band_edges_nm,
                "detector_shape": np.array(shape),
                "modulation_period_s": cycle_s,
                "n_substeps": n_sub,
            },
        )

    c.science.reset()
    pending: deque[tuple[int, int, np.ndarray]] = deque()  # (apply at sub-step, frame, cmds)
    dm_opd = c.dm.opd_nm(integrator.commands)
    frame_rows: list[tuple[float, float, int, int]] = []
    applied_s: list[float] = []
    detected_per_cycle = np.zeros(n_cycles, dtype=np.int64)
    last_counts = np.zeros((n_bands, *shape))
    turbulence = atmosphere.opd_nm()
    start = time.perf_counter()
    done = 0
    interrupted = False
    try:
        for cycle in range(n_cycles):
            strehl = math.nan
            for s in range(n_sub):
                j = cycle * n_sub + s
                while pending and pending[0][0] <= j:
                    _, index, commands = pending.popleft()
                    dm_opd = c.dm.opd_nm(commands)
                    applied_s[index] = j * sub_s
                if j and (per_substep or s == 0):
                    turbulence = atmosphere.next_opd_nm()
                residual = turbulence - dm_opd
                if s == 0:
                    strehl = c.science.record(residual)
                mean = optics.intensity(residual, s) * photons_per_substep
                for events in stream.slice_events(mean, j * sub_s, sub_s, rng):
                    detected_per_cycle[cycle] += len(events)
                    if writer is not None:
                        writer.write(events)
                    builder.push(events)
                frame = builder.end_substep(j, (j + 1) * sub_s)
                if frame is None:
                    continue
                last_counts = frame.counts
                slopes = c.sensor.slopes_from_frames(frame.counts)
                commands = integrator.step(cm @ slopes.astype(cm.dtype)).copy()
                due = max(j + 1, math.ceil(frame.t_end_s / sub_s + latency_substeps - 1e-9))
                pending.append((due, len(frame_rows), commands))
                frame_rows.append(
                    (frame.t_start_s, frame.t_end_s, frame.n_photons, frame.superseded)
                )
                applied_s.append(math.nan)
            done = cycle + 1
            if on_frame is not None:
                on_frame(cycle, n_cycles, strehl)
    except KeyboardInterrupt:
        interrupted = True
    elapsed = time.perf_counter() - start
    if writer is not None:
        writer.metadata["duration_s"] = np.asarray(done * cycle_s)
        writer.close()

    rows = np.array(frame_rows, dtype=float).reshape(-1, 4)
    telemetry = {
        "frame_t_start_s": rows[:, 0],
        "frame_t_end_s": rows[:, 1],
        "frame_photons": rows[:, 2].astype(np.int64),
        "frame_superseded": rows[:, 3].astype(np.int64),
        "frame_dm_applied_s": np.array(applied_s, dtype=float),
        "detected_photons_per_cycle": detected_per_cycle[:done],
    }
    return LoopResult(
        strehl=np.array(c.science.strehl_history),
        residual_rms_nm=np.array(c.science.rms_history),
        long_exposure_strehl=c.science.long_exposure_strehl,
        long_exposure_psf=c.science.long_exposure_psf,
        true_modes_nm=None,
        measured_modes_nm=None,
        seconds_per_frame=elapsed / max(done, 1),
        last_frames=np.asarray(last_counts),
        timings_s=dict(c.timings_s),
        interrupted=interrupted,
        stream_telemetry=telemetry
        | {
            "frame_builder": fb.type,
            "n_substeps": n_sub,
            "substep_s": sub_s,
            "simulated_s": done * cycle_s,
            "photons_arrived": stream.photons_arrived,
            "photons_lost_dead_time": stream.photons_lost_dead_time,
        },
    )
