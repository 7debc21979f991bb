"""One point of a sweep: its configuration, its fingerprint, its run and its result row.

A point is the base configuration with the point's overrides and seed (and the
sweep's frames). Its *fingerprint* hashes everything that determines its result (the
canonical resolved configuration, the package version and :data:`MODEL_REVISION`):
a stored row is reused on it alone, by a resumed sweep and through a shared store.
:func:`run_point` runs the closed loop and writes ``points/<id>.json`` with its
integrity record; every scheduler calls it.
"""

from __future__ import annotations

import json
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from soapy_pwfs._version import __version__
from soapy_pwfs.assembly import Plan, plan_from_dict
from soapy_pwfs.config.loader import apply_override, config_to_dict, fingerprint_dict
from soapy_pwfs.config.profiles import shortened_burn_in
from soapy_pwfs.experiments.records import write_row
from soapy_pwfs.experiments.sweep_grid import SweepPoint
from soapy_pwfs.loop import Simulation
from soapy_pwfs.runtime.cache import hash_inputs

__all__ = ["MODEL_REVISION", "HalfExposures", "fingerprint", "run_point"]


#: Bump when a change of the code alters the result of an unchanged configuration
#: (physics, numerics, random draws): every stored run then reads as stale and is
#: recomputed. A stored run is reused on its configuration's fingerprint alone, across
#: sessions and machines (results/paper/store), so this is what keeps a campaign from
#: mixing results of two models. 0 leaves the fingerprints of the first campaign as
#: they were.
MODEL_REVISION = 0


def partial_revisions(config) -> dict[str, int]:
    """Model changes that alter only some configurations' results, by the part they
    touch: a configuration that uses the part gets a new fingerprint (its stored runs
    read as stale), every other keeps its own (a campaign that never used the part is
    not recomputed for nothing).

    - ``stellar_band_integral``: ``photometry.model: stellar`` band photons integrated
      over the band (before: centre density x width).
    - ``sample_points``: wavelength samples (``wfs.spectral_samples`` > 1) propagate
      the modulation points of their own radius (before: their band centre's count).
    - ``dead_time_statistics``: a detector with dead time counts sub-Poisson, its bins
      anticorrelated, in its frames and its noise weights (before: Poisson around the
      mean loss).
    """
    revisions = {}
    if getattr(config.photometry, "model", None) == "stellar":
        revisions["stellar_band_integral"] = 1
    samples = getattr(config.wfs, "spectral_samples", None)
    if samples is not None and max(np.atleast_1d(samples)) > 1:
        revisions["sample_points"] = 1
    if float(getattr(config.detector, "dead_time_us", 0.0) or 0.0) > 0.0:
        revisions["dead_time_statistics"] = 1
    return revisions


def fingerprint(config) -> str:
    """Hash of everything that determines a point's result: resolved configuration
    (its canonical form, :func:`~soapy_pwfs.config.loader.fingerprint_dict`), package
    version, :data:`MODEL_REVISION` and the :func:`partial_revisions` it uses."""
    payload = {"config": fingerprint_dict(config), "version": __version__}
    if MODEL_REVISION:
        payload["model_revision"] = MODEL_REVISION
    revisions = partial_revisions(config)
    if revisions:
        payload["model_revisions"] = revisions
    return hash_inputs(payload)


def point_plan(base: Mapping[str, Any], point: SweepPoint, frames: int | None) -> Plan:
    """The resolved plan of one point: ``base`` with the point's overrides, seed and
    frames (the burn-in shortened when it no longer fits)."""
    data = json.loads(json.dumps(base))
    for key, value in point.overrides:
        apply_override(data, key, value)
    data["seed"] = point.seed
    if frames is not None:
        apply_override(data, "loop.frames", frames)
        burn = data.get("loop", {}).get("burn_in_frames", 100)
        if burn >= frames:
            apply_override(data, "loop.burn_in_frames", shortened_burn_in(frames))
    return plan_from_dict(data)


def point_config(base: Mapping[str, Any], point: SweepPoint, frames: int | None):
    """The resolved configuration of one point (:func:`point_plan`'s)."""
    return point_plan(base, point, frames).config


def run_point(base: Mapping[str, Any], point: SweepPoint, frames: int | None, out_dir: str) -> dict:
    """Run one point and write its JSON result (used by every scheduler).

    Raises
    ------
    KeyboardInterrupt
        When the run was stopped (Ctrl-C, SIGTERM): the cut-short point is not written.
    """
    plan = point_plan(base, point, frames)  # resolved once: the simulation takes it
    config = plan.config
    t0 = time.perf_counter()
    sim = Simulation(plan)
    burn = config.loop.burn_in_frames
    halves = HalfExposures(sim.components.science, burn, config.loop.frames)
    result = sim.run(on_frame=halves, modal_telemetry=False)  # a point never keeps it
    if result.interrupted:
        raise KeyboardInterrupt
    summary = result.summary(burn)
    row = {
        "point_id": point.point_id,
        **dict(point.labels),
        "seed": point.seed,
        "long_exposure_strehl": summary["long_exposure_strehl"],
        "mean_strehl": summary["mean_instantaneous_strehl"],
        "residual_rms_nm": summary["residual_rms_nm_mean"],
        "residual_rms_nm_last10pct": float(
            np.mean(result.residual_rms_nm[-max(1, len(result.strehl) // 10) :])
        ),
        "long_exposure_strehl_halves": halves.strehls(),
        "photons_per_frame": [float(p) for p in sim.components.photons_per_band],
        "seconds_per_frame": result.seconds_per_frame,
        "wall_s": time.perf_counter() - t0,
        "frames": len(result.strehl),
        "empty_frames": result.empty_frames,
        "overrides": dict(point.overrides),
        "fingerprint": fingerprint(config),
        "version": __version__,
        "config": config_to_dict(config),
    }
    if result.precision is not None:  # loop.strehl_precision: the stopping rule's record
        row["precision"] = result.precision
    write_point(Path(out_dir), row)
    return row


class HalfExposures:
    """``on_frame`` callback: the long-exposure Strehl of each half of the frames after
    burn-in, so a finished run says how far its long exposure is from converged.

    The science camera's running sum is copied once, at the middle frame; the second
    half is the final sum minus that copy.
    """

    def __init__(self, science, burn_in: int, frames: int) -> None:
        self.science = science
        # the frame count at the split: half the frames after burn-in lie before it
        self.middle = burn_in + (frames - burn_in) // 2
        self.burn_in = burn_in
        self._first: np.ndarray | None = None
        self._first_frames = 0

    def __call__(self, k: int, frames: int, strehl: float) -> None:
        if k + 1 == self.middle:
            self._first = self.science.long_exposure_sum.copy()
            self._first_frames = self.science.long_frames

    def strehls(self) -> list[float] | None:
        """``[first half, second half]`` long-exposure Strehl; None for a short run."""
        sci = self.science
        second_frames = sci.long_frames - self._first_frames
        if self._first is None or self._first_frames == 0 or second_frames <= 0:
            return None
        return [
            sci.strehl_of_sum(self._first, self._first_frames),
            sci.strehl_of_sum(sci.long_exposure_sum - self._first, second_frames),
        ]


def write_point(out_dir: Path, row: dict) -> None:
    path = out_dir / "points" / f"{row['point_id']}.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    write_row(path, row)  # with its integrity record
