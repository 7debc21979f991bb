"""The closed loops of an energy-resolution study, as a resumable sweep.

The study's definition and its noise table live in
:mod:`soapy_pwfs.analysis.energy_resolution`; this module runs the loops it names (the
``loops`` section) through :func:`soapy_pwfs.experiments.sweep.run_sweep`, whose
pre-pass calibrates their shared optics once.
"""

from __future__ import annotations

from pathlib import Path

from soapy_pwfs.analysis.energy_resolution import (
    EnergyResolutionStudy,
    Report,
    variant_overrides,
)
from soapy_pwfs.errors import ConfigError
from soapy_pwfs.experiments.sweep import run_sweep


def run_loops(
    study: EnergyResolutionStudy,
    out_dir: Path,
    report: Report | None = None,
    store: Path | None = None,
    scheduler: str = "serial",
) -> list[dict]:
    """Closed loops of the ``loops`` variants over ``loops.magnitudes`` (a resumable
    sweep in ``out_dir``; the shared calibration is the sweep's own)."""
    loops = study.loops
    if not loops.get("variants") or not loops.get("magnitudes"):
        raise ConfigError("loops", "needs variants and magnitudes to run closed loops")
    labels = variant_overrides(study)
    return run_sweep(
        study.base,
        {"photometry.magnitude": list(loops["magnitudes"])},
        seeds=int(loops.get("seeds", 1)),
        out_dir=out_dir,
        frames=loops.get("frames"),
        variants={label: labels[label] for label in loops["variants"]},
        progress=report,
        overrides=study.overrides,
        store=store,
        scheduler=scheduler,
    )
