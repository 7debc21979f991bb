"""One optics pass for every configuration that only reads the same light differently.

An energy-resolution study calibrates the same pyramid behind a CCD and behind MKIDs
at several resolving powers and energy binnings: each configuration has its own
interaction matrix (its band confusion, QE, reduction), but the costly part of every
one of them, the channels' images of each push and pull, is the same. This module
groups configurations by what their optics depend on, propagates each group's pushes
and pulls once, and stores every configuration's matrix in the cache under its own key
(:func:`soapy_pwfs.assembly.build.calibration_inputs`), where ``soapy_pwfs run`` and
the sweeps find it. Each stored matrix is the one the configuration's own calibration
measures, bit for bit (tested): sharing changes the cost, never a result.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from soapy_pwfs.assembly.build import (
    build_detector,
    build_dm,
    build_optics,
    build_sensor,
    calibrate,
    calibration_chunks,
    calibration_inputs,
    calibration_part_inputs,
    dm_key,
)
from soapy_pwfs.assembly.plan import Plan, resolve
from soapy_pwfs.config.schema import SimulationConfig
from soapy_pwfs.families.protocols import modulation_points
from soapy_pwfs.families.sensor import PolychromaticSensor, interaction_matrices
from soapy_pwfs.runtime.cache import DiskCache, hash_inputs

Report = Callable[[str], None]

#: ``wfs`` keys that place the bands; the channels they give enter the optics key
#: instead, so two binnings of the same channels share their optics.
_BAND_KEYS = ("wavelengths_nm", "bandwidths_nm", "spectral_samples")


@dataclass
class _Member:
    """A configuration of a group: its plan, calibration inputs and sensor."""

    plan: Plan
    inputs: dict
    sensor: PolychromaticSensor | None = None


def optics_key(plan: Plan) -> str:
    """Hash of what the channels' push-pull images of a configuration depend on.

    The detector, the photons and the band reduction are left out (they act on the
    images); the bands are replaced by the channels they give (wavelengths and
    modulation points of every channel), so that any binning of the same channels
    shares one optics pass.
    """
    config = plan.config
    wfs = {k: v for k, v in plan.wfs.cache_key().items() if k not in _BAND_KEYS}
    sampling = plan.sampling
    if sampling is not None:
        channels = np.round(sampling.wavelengths_nm, 9).tolist()
        widths = np.round(sampling.upper_nm - sampling.lower_nm, 9).tolist()
    else:
        channels, widths = list(config.wfs.wavelengths_nm), None
    inputs = calibration_inputs(plan)
    shared = {
        key: inputs[key]
        for key in ("version", "telescope", "pushpull_nm", "precision", "fft_planner", "dispersion")
        if key in inputs
    }
    return hash_inputs(
        json.loads(
            json.dumps(
                shared
                | {
                    "wfs": wfs,
                    "channels_nm": channels,
                    "channel_widths_nm": widths,
                    "points": list(modulation_points(plan.wfs) or ()),
                    "dm": dm_key(config),
                },
                default=str,
            )
        )
    )


def _calibrated(cache: DiskCache, inputs: dict) -> bool:
    return cache.path("interaction", hash_inputs(inputs)).exists()


def _part_cached(cache: DiskCache, inputs: dict, lo: int, hi: int) -> bool:
    key = hash_inputs(calibration_part_inputs(inputs, lo, hi))
    return cache.path("interaction_part", key).exists()


def calibrate_together(
    configs: Sequence[SimulationConfig],
    cache_dir: Path | None = None,
    report: Report | None = None,
    min_group: int = 1,
) -> int:
    """Calibrate every configuration not yet in the cache, one optics pass per group.

    Parameters
    ----------
    configs : sequence of SimulationConfig
        Any configurations (duplicates and already calibrated ones are skipped).
    cache_dir : pathlib.Path, optional
        The cache (default :func:`soapy_pwfs.runtime.cache.default_cache_dir`).
    report : callable, optional
        Called with a line per group and per stored chunk.
    min_group : int
        Groups with fewer configurations to calibrate are left to their own runs
        (a sweep calibrates ahead only what sharing makes cheaper).

    Returns
    -------
    int
        Optics passes made (groups that needed a calibration).

    Notes
    -----
    A group of one is the configuration's own calibration. Configurations whose
    detector sees the light point by point through the modulation (dead time) are
    calibrated on their own. Every chunk is stored as it is done, for every member, so
    an interrupted pass resumes where it stopped.
    """
    report = report or (lambda line: None)
    groups: dict[str, list[_Member]] = {}
    seen: set[str] = set()
    for config in configs:
        plan = resolve(config)
        cache = DiskCache(cache_dir, config.numerics.cache)
        if not config.numerics.cache:
            continue  # nothing would be kept for the run to read
        inputs = calibration_inputs(plan)
        key = hash_inputs(inputs)
        if key in seen or _calibrated(cache, inputs):
            continue
        seen.add(key)
        groups.setdefault(optics_key(plan), []).append(_Member(plan, inputs))
    passes = 0
    for members in groups.values():
        if len(members) < min_group:
            continue
        passes += _calibrate_group(members, cache_dir, report)
    return passes


def _calibrate_group(members: list[_Member], cache_dir: Path | None, report: Report) -> int:
    """One optics pass for the members' missing chunks; then every member's matrix."""
    first = members[0].plan
    config = first.config
    cache = DiskCache(cache_dir, config.numerics.cache)
    pupil, optics = build_optics(first)
    dm = build_dm(config, pupil, cache)
    for member in members:
        member.sensor = build_sensor(member.plan, optics, build_detector(member.plan))
    alone = [m for m in members if not m.sensor.images_suffice]
    shared = [m for m in members if m.sensor.images_suffice]
    if len(shared) > 1:
        report(
            f"calibration: one optics pass for {len(shared)} configurations "
            f"({', '.join(m.plan.config.name for m in shared[:4])}"
            f"{', ...' if len(shared) > 4 else ''})"
        )
    amplitude = config.control.pushpull_nm
    for lo, hi in calibration_chunks(dm.n_modes):
        todo = [m for m in shared if not _part_cached(cache, m.inputs, lo, hi)]
        if not todo:
            continue
        columns = interaction_matrices(
            [m.sensor for m in todo], dm.opd_nm, dm.n_modes, amplitude, modes=(lo, hi)
        )
        for member, part in zip(todo, columns, strict=True):
            inputs = calibration_part_inputs(member.inputs, lo, hi)
            cache.save("interaction_part", hash_inputs(inputs), inputs=inputs, columns=part)
        report(f"  modes {lo}-{hi - 1} stored for {len(todo)} configuration(s)")
    for member in shared + alone:
        calibrate(member.plan, member.sensor, dm, cache)
    return 1 if shared else 0
