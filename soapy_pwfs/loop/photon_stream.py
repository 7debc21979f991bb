"""The photon stream as a frame source of the one loop.

Its parts (sub-step optics, the dated read-out, the frame builder) are assembled by
:mod:`soapy_pwfs.assembly.photon_stream`.

Time runs in sub-steps of the modulation cycle (``frame_builder.n_substeps`` per
``1 / loop.frame_rate_hz``). At sub-step ``j`` (start ``t_j = j dt``) the source takes
the sub-step's pupil images (only its modulation points) times the photons of ``dt``
as the mean photons per band and pixel; the MKID stream draws, dates, dead-times and
energy-sorts them in chunks; the frame builder takes the events and, when it finishes a
frame (at most one per sub-step), the source returns its slopes with the sub-step its
command is due: the first boundary at or after ``t_end + latency_us`` (never before
``t_{j+1}``). With ``fixed_exposure``, zero latency and ``delay_frames = 1`` this is the
frame model's schedule: a frame integrates one cycle and its command acts from the
start of the next one.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from soapy_pwfs.assembly.build import Components
from soapy_pwfs.assembly.photon_stream import StreamParts
from soapy_pwfs.loop.sources import Measurement


class PhotonStreamSource:
    """Frames built from time-stamped photons.

    Parameters
    ----------
    components : Components
        The built simulation: its sensor (slopes of the built frames) and its one
        atmosphere (read every :attr:`~soapy_pwfs.assembly.plan.Plan.turbulence_step_s`).
    parts : StreamParts
        Sub-step optics, the detector's dated read-out, the frame builder, the photon
        table (:func:`~soapy_pwfs.assembly.photon_stream.build_stream_parts`).
    n_cycles : int
        Modulation cycles the run will simulate (sizes the per-cycle counts).
    rng : numpy.random.Generator
        The photon draws.
    """

    def __init__(
        self,
        components: Components,
        parts: StreamParts,
        n_cycles: int,
        rng: np.random.Generator,
    ) -> None:
        fb = components.config.frame_builder
        self.sensor = components.sensor
        self.atmosphere = components.atmosphere
        self.rng = rng
        self.n_substeps = parts.n_substeps
        self.turbulence_every_substep = fb.turbulence_update == "substep"
        self.cycle_s = parts.cycle_s
        self.substep_s = self.cycle_s / self.n_substeps
        self.optics = parts.optics
        self.stream = parts.events
        self.builder = parts.builder
        self.writer = parts.writer
        self.frame_builder = fb.type
        self.initial_frames = np.zeros(
            (components.detector.n_output_bands, *components.detector.shape)
        )
        self.photons_per_substep = parts.photons_per_substep
        self.latency_substeps = fb.latency_us * 1e-6 / self.substep_s
        self.frame_rows: list[tuple[float, float, int, int]] = []
        self.detected_per_cycle = np.zeros(n_cycles, dtype=np.int64)

    def sense(
        self, residual: np.ndarray, substep: int, after_optics: Callable[[], object]
    ) -> Measurement | None:
        """Photons of one sub-step into the frame builder; a measurement when it finishes
        a frame."""
        j, sub_s = substep, self.substep_s
        cycle, s = divmod(j, self.n_substeps)
        mean = self.optics.intensity(residual, s) * self.photons_per_substep
        after_optics()
        for events in self.stream.slice_events(mean, j * sub_s, sub_s, self.rng):
            self.detected_per_cycle[cycle] += len(events)
            if self.writer is not None:
                self.writer.write(events)
            self.builder.push(events)
        frame = self.builder.end_substep(j, (j + 1) * sub_s)
        if frame is None:
            return None
        slopes = self.sensor.slopes_from_frames(frame.counts)
        due = max(j + 1, math.ceil(frame.t_end_s / sub_s + self.latency_substeps - 1e-9))
        self.frame_rows.append((frame.t_start_s, frame.t_end_s, frame.n_photons, frame.superseded))
        return Measurement(frame.counts, slopes, due)

    def finish(self, cycles_done: int, applied_substeps: list[int | None]) -> dict:
        """Close the photon table; the per-frame schedule and counts for the result."""
        if self.writer is not None:
            self.writer.metadata["duration_s"] = np.asarray(cycles_done * self.cycle_s)
            self.writer.close()
        rows = np.array(self.frame_rows, dtype=float).reshape(-1, 4)
        applied = [math.nan if j is None else j * self.substep_s for j in applied_substeps]
        return {
            "frame_t_start_s": rows[:, 0],
            "frame_t_end_s": rows[:, 1],
            "frame_photons": rows[:, 2].astype(np.int64),
            "frame_superseded": rows[:, 3].astype(np.int64),
            "frame_dm_applied_s": np.array(applied, dtype=float),
            "detected_photons_per_cycle": self.detected_per_cycle[:cycles_done],
            "frame_builder": self.frame_builder,
            "n_substeps": self.n_substeps,
            "substep_s": self.substep_s,
            "simulated_s": cycles_done * self.cycle_s,
            "photons_arrived": self.stream.photons_arrived,
            "photons_lost_dead_time": self.stream.photons_lost_dead_time,
        }
