"""What a closed-loop run returns: per-frame telemetry and the summary scalars.

The one loop (:mod:`soapy_pwfs.loop.engine`), on the frame model or the photon stream,
returns a :class:`LoopResult`; :mod:`soapy_pwfs.interfaces.outputs` writes it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np


@dataclass
class LoopResult:
    """Telemetry and summary of a closed-loop run."""

    strehl: np.ndarray
    residual_rms_nm: np.ndarray
    long_exposure_strehl: float
    long_exposure_psf: np.ndarray
    true_modes_nm: np.ndarray | None
    measured_modes_nm: np.ndarray | None
    seconds_per_frame: float
    last_frames: np.ndarray
    timings_s: dict[str, float] = field(default_factory=dict)
    interrupted: bool = False
    band_measured_modes_nm: np.ndarray | None = None
    #: Photon-stream runs only: per-frame schedule and counts (soapy_pwfs.loop.photon_stream).
    stream_telemetry: dict | None = None
    empty_frames: int = 0
    #: (frames, bands, modes) on-line optical gains (control.optical_gain_compensation)
    estimated_optical_gains: np.ndarray | None = None
    #: ``control.modal_gains: optimized``: ``gain_update_frames`` (updates,), the
    #: ``gain_updates`` (updates, modes) and the optical gains they used (``gain_update_og``)
    modal_gain_updates: dict[str, np.ndarray] | None = None
    #: residual OPD (nm) at the frames asked for by ``Simulation.run(keep_residuals_at=)``
    residual_snapshots: dict[int, np.ndarray] = field(default_factory=dict)
    #: (modes,) optical gains of the loop's estimate measured by the ideal probe around
    #: residuals of the analysed frames (fixed gains with modal telemetry): what the
    #: error budget divides by (soapy_pwfs.analysis.run_budget)
    budget_optical_gains: np.ndarray | None = None
    #: ``loop.strehl_precision > 0``: the stopping rule's target, whether it was reached,
    #: the batch-means error and each batch's long-exposure Strehl
    #: (soapy_pwfs.loop.precision)
    precision: dict | None = None

    def summary(self, burn_in: int) -> dict:
        """Scalars for summary.json.

        A run stopped before the end of burn-in has no statistics: those values are
        None and ``note`` says why (never NaN).
        """
        after = slice(burn_in, None)
        rms = self.residual_rms_nm[after]
        extra = {}
        if self.stream_telemetry is not None:
            extra = {"stream": stream_summary(self.stream_telemetry)}
        out = extra | {
            "long_exposure_strehl": self.long_exposure_strehl if len(rms) else None,
            "mean_instantaneous_strehl": float(np.mean(self.strehl[after])) if len(rms) else None,
            "residual_rms_nm_mean": float(np.mean(rms)) if len(rms) else None,
            "residual_rms_nm_last100": (
                float(np.mean(self.residual_rms_nm[-100:])) if len(self.strehl) else None
            ),
            "seconds_per_frame": self.seconds_per_frame,
            "interrupted": self.interrupted,
            "empty_frames": self.empty_frames,
        }
        if self.precision is not None:
            out["precision"] = self.precision
        if not len(rms):
            out["note"] = (
                f"stopped after {len(self.strehl)} frames, before the end of the "
                f"{burn_in}-frame burn-in: no statistics"
            )
        return out


def stream_summary(telemetry: dict) -> dict:
    """Scalars of the stream telemetry for summary.json."""
    start, end = telemetry["frame_t_start_s"], telemetry["frame_t_end_s"]
    applied = telemetry["frame_dm_applied_s"]
    simulated = float(telemetry["simulated_s"])
    ok = np.isfinite(applied)
    arrived = max(int(telemetry["photons_arrived"]), 1)
    return {
        "frame_builder": telemetry["frame_builder"],
        "n_substeps": int(telemetry["n_substeps"]),
        "frames_built": int(end.size),
        "frames_superseded": int(telemetry["frame_superseded"].sum()),
        "mean_frame_rate_hz": end.size / simulated if simulated > 0 else math.nan,
        "mean_frame_duration_s": float(np.mean(end - start)) if end.size else math.nan,
        "mean_photons_per_frame": (
            float(np.mean(telemetry["frame_photons"])) if end.size else math.nan
        ),
        "mean_dm_latency_s": float(np.mean(applied[ok] - end[ok])) if ok.any() else math.nan,
        "dead_time_loss_fraction": telemetry["photons_lost_dead_time"] / arrived,
    }
