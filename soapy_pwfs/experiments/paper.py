"""The paper's figures as runnable definitions (``conf/paper/*.yaml``).

A paper definition names a base configuration, overrides common to every run, and one
or more *profiles* (``quick``: minutes on 2 cores; ``full``: the paper's statistics).
Its ``kind`` says what is computed:

``sweep``
    Strehl against an x axis (``photometry.magnitude`` or photons per frame), one
    curve per variant, mean and spread over atmospheres (seeds). Runs through
    :func:`~soapy_pwfs.experiments.sweep.run_sweep`, so it is resumable point by
    point. A variant may carry ``photon_share``: the fraction of the x-axis photons
    each of its bands receives (0.5 for a two-band sensor compared at equal total
    photons per frame, as in the paper's "Strehl vs photons per frame").
``module``
    The residual phase after a few closed-loop frames, the modulated PSF at the tip
    and the noiseless detector frames, per band (the paper's module illustration).
``flux``
    Magnitude -> detected photons per frame per band.
``gains``
    True vs measured modal amplitudes of chosen KL modes per band in closed loop, with
    the gains of the paper's fit and of the feedback-free push-pull method.

Every kind writes ``table.csv`` and ``figure.png`` in ``<out>/<profile>/``. Reading
a definition is :mod:`~soapy_pwfs.experiments.paper_definition`'s, the sweep kind
:mod:`~soapy_pwfs.experiments.paper_sweep`'s; this module runs a figure and computes
the other kinds.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from soapy_pwfs.analysis.figures import magnitude_flux_figure
from soapy_pwfs.analysis.optical_gains import optical_gains, sensitivity_gains
from soapy_pwfs.control.integrator import Integrator
from soapy_pwfs.control.reconstructor import svd_control_matrix
from soapy_pwfs.errors import ConfigError
from soapy_pwfs.experiments.paper_definition import PaperFigure, config_for, load_paper_figure
from soapy_pwfs.experiments.paper_sweep import run_paper_sweep, write_rows_csv
from soapy_pwfs.interfaces.preflight import check_output_dir
from soapy_pwfs.loop import Simulation
from soapy_pwfs.runtime.cache import atomic_write_text
from soapy_pwfs.runtime.threads import single_threaded_blas

Report = Callable[[str], None]


def closed_loop_states(sim, frames: int, keep: Callable[[int], bool]):
    """Run a closed loop like :class:`~soapy_pwfs.loop.Simulation` and keep states.

    Yields ``(k, residual_opd_nm, true_modes_nm, estimate_nm, slopes)`` for the frames
    where ``keep(k)`` is true (noisy detection as in the loop). The loop itself is
    the package's: same components, same order of operations, one frame of delay.
    """

    c = sim.components
    cfg = sim.config
    rng = np.random.default_rng([cfg.seed, 2])
    integrator = Integrator(
        c.dm.n_modes, cfg.control.gain, cfg.control.delay_frames, cfg.control.leak
    )
    cm = c.control.matrix
    commands = integrator.commands
    with single_threaded_blas():
        for k in range(frames):
            residual = c.atmosphere.opd_nm() - c.dm.opd_nm(commands)
            _, slopes = c.sensor.measure(residual, rng)
            estimate = cm @ slopes
            if keep(k):
                yield k, residual, c.dm.project(residual), estimate, slopes
            commands = integrator.step(estimate)
            c.atmosphere.step()


def _run_module(fig: PaperFigure, out: Path, profile: str, report: Report):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    after = int(fig.extra.get("frames_closed", 10))
    config = config_for(fig)
    report(f"module: building {config.name} ({config.wfs.oversampling} phase px per detector px)")
    sim = Simulation(config)
    states = list(closed_loop_states(sim, after, lambda k: k == after - 1))
    residual = states[-1][1]
    pyr = sim.components.optics
    pupil = sim.components.pupil
    frames = pyr.intensity(residual)
    rows = []
    f, axes = plt.subplots(pyr.n_bands, 3, figsize=(11, 3.5 * pyr.n_bands), squeeze=False)
    for b, band in enumerate(pyr.bands):
        w = band.wavelength_nm
        inside = pupil > 0
        piston_free = residual - residual[inside].mean()  # piston is invisible to the WFS
        phase = np.where(inside, 2 * np.pi * piston_free / w, np.nan)
        psf = band.focal_intensity(residual)
        c = psf.shape[0] // 2
        half = int(
            min(c, (band.modulation_lambda_over_d + 6) * pyr.geometry.focal_px_per_lambda_over_d)
        )
        crop = psf[c - half : c + half, c - half : c + half]
        lod = half / pyr.geometry.focal_px_per_lambda_over_d
        ax = axes[b]
        im = ax[0].imshow(phase, origin="lower", cmap="RdBu_r")
        f.colorbar(im, ax=ax[0], fraction=0.046, label="rad")
        ax[0].set_title(f"{w:g} nm: residual phase after {after} closed-loop frames", fontsize=8)
        im = ax[1].imshow(
            np.log10(np.maximum(crop / crop.max(), 1e-5)),
            origin="lower",
            cmap="inferno",
            extent=[-lod, lod, -lod, lod],
        )
        f.colorbar(im, ax=ax[1], fraction=0.046, label="log10")
        ax[1].set_title(
            f"modulated PSF at the tip ({band.modulation_lambda_over_d:.2f} lambda/D, "
            f"{band.n_modulation_points} points)",
            fontsize=8,
        )
        ax[1].set_xlabel("lambda/D")
        im = ax[2].imshow(frames[b], origin="lower", cmap="viridis")
        f.colorbar(im, ax=ax[2], fraction=0.046)
        ax[2].set_title("noiseless detector frame", fontsize=8)
        rms = float(np.nanstd(phase))
        rows.append(
            {
                "wavelength_nm": w,
                "frames_closed": after,
                "residual_phase_rms_rad": round(rms, 4),
                "residual_rms_nm": round(float(np.std(residual[inside])), 2),
                "modulation_lambda_over_d": round(band.modulation_lambda_over_d, 3),
                "modulation_points": band.n_modulation_points,
            }
        )
    f.suptitle(f"{fig.title} ({profile} profile)", fontsize=9)
    f.tight_layout()
    f.savefig(out / "figure.png", dpi=80)
    plt.close(f)
    write_rows_csv(out / "table.csv", rows)
    return [out / "table.csv", out / "figure.png"]


def _run_flux(fig: PaperFigure, out: Path, profile: str, report: Report):

    config = config_for(fig)
    mags = fig.x_values or None
    csv_path, png = magnitude_flux_figure(config, out, magnitudes=mags)
    csv_path.replace(out / "table.csv")
    png.replace(out / "figure.png")
    return [out / "table.csv", out / "figure.png"]


def _run_gains(fig: PaperFigure, out: Path, profile: str, report: Report):
    """Closed-loop fit and feedback-free gains per band for chosen KL modes."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    modes = [int(m) for m in fig.extra.get("modes", [16, 305])]
    snapshots = int(fig.extra.get("snapshots", 5))
    config = config_for(fig)
    frames = config.loop.frames
    burn = config.loop.burn_in_frames
    report(f"gains: {frames} frames of {config.name}, modes {modes}")
    sim = Simulation(config)
    c = sim.components
    slices = c.sensor.channel_slices
    band_cms = [svd_control_matrix(c.interaction[rows]).matrix for rows in slices]
    snap_at = set(np.linspace(burn, frames - 1, snapshots).astype(int).tolist())
    true, measured, residuals = [], [], []
    for k, residual, truth, _, slopes in closed_loop_states(sim, frames, lambda k: k >= burn):
        true.append(truth[modes])
        measured.append(
            [cm[modes] @ slopes[rows] for rows, cm in zip(slices, band_cms, strict=True)]
        )
        if k in snap_at:
            residuals.append(residual)
    true = np.array(true)  # (frames, modes)
    measured = np.array(measured)  # (frames, bands, modes)
    rows = []
    waves = list(config.wfs.wavelengths_nm)
    if len(slices) != len(waves):
        raise ConfigError(
            "control.scheme", "the gains figure needs a scheme that keeps bands apart"
        )
    free = []
    for rows_b, cm in zip(slices, band_cms, strict=True):
        full = np.zeros((c.dm.n_modes, c.sensor.n_slopes))
        full[:, rows_b] = cm
        g = [
            sensitivity_gains(c.sensor, c.dm, full, r, amplitude_nm=10.0, modes=modes)
            for r in residuals
        ]
        free.append(np.mean(g, axis=0))
    fit = np.array([optical_gains(true, measured[:, b]) for b in range(len(waves))])
    for b, w in enumerate(waves):
        for i, m in enumerate(modes):
            rows.append(
                {
                    "wavelength_nm": w,
                    "kl_mode": m,
                    "gain_closed_loop_fit": round(float(fit[b, i]), 4),
                    "gain_feedback_free": round(float(free[b][i]), 4),
                    "true_rms_nm": round(float(np.std(true[:, i])), 3),
                    "frames_fitted": len(true),
                    "snapshots": len(residuals),
                }
            )
    write_rows_csv(out / "table.csv", rows)
    np.savez_compressed(out / "telemetry.npz", true_nm=true, measured_nm=measured, modes=modes)
    f, axes = plt.subplots(1, len(modes), figsize=(5 * len(modes), 4.2), squeeze=False)
    for i, m in enumerate(modes):
        ax = axes[0, i]
        lim = 1.1 * np.max(np.abs(true[:, i])) or 1.0
        for b, w in enumerate(waves):
            ax.plot(
                true[:, i],
                measured[:, b, i],
                ".",
                color=f"C{b}",
                ms=2,
                alpha=0.4,
                label=f"{w:g} nm: fit {fit[b, i]:.2f}, feedback-free {free[b][i]:.2f}",
            )
            ax.plot([-lim, lim], [-lim * fit[b, i], lim * fit[b, i]], lw=0.8, color=f"C{b}")
        ax.plot([-lim, lim], [-lim, lim], "k:", lw=0.8)
        ax.set_xlabel(f"true amplitude of KL mode {m} [nm]")
        ax.set_ylabel("measured [nm]")
        ax.legend(fontsize=7)
    f.suptitle(f"{fig.title} ({profile} profile, {len(true)} frames)", fontsize=9)
    f.tight_layout()
    f.savefig(out / "figure.png", dpi=90)
    plt.close(f)
    return [out / "table.csv", out / "figure.png"]


def run_paper_figure(
    path: str | Path,
    profile: str = "quick",
    out: str | Path | None = None,
    overrides: Mapping[str, Any] | None = None,
    scheduler: str = "serial",
    progress: Report | None = None,
    tables_only: bool = False,
    store: str | Path | None = None,
    only_variants: Sequence[str] | None = None,
) -> list[Path]:
    """Compute one paper figure; returns the written table and figure paths.

    The output folder is ``<out>/<profile>`` (default ``runs/paper/<name>/<profile>``);
    sweeps resume there. Every configuration is validated before anything runs.
    ``tables_only`` writes the table and figure of a sweep's finished points without
    running anything (progress of a long campaign). ``store`` is the folder of finished
    runs shared between figures (default ``store`` beside the figure's folder, i.e.
    ``runs/paper/store``): a run another figure already made is taken from it.
    """
    fig = load_paper_figure(path, profile, overrides, only_variants)
    report = progress or (lambda line: None)
    root = Path(out) if out is not None else Path("runs") / "paper" / fig.name
    folder = check_output_dir(root / profile)
    if store is not None:
        check_output_dir(Path(store), "--store")
    if folder.is_dir() and any(folder.iterdir()) and not (folder / "definition.json").exists():
        raise ConfigError(
            "--out",
            f"{folder} is a non-empty folder that is not a paper figure's (no "
            "definition.json): its table.csv and figure.png would be replaced; choose "
            "another --out",
        )
    folder.mkdir(parents=True, exist_ok=True)
    # Validate now: a sweep validates its points, the others their one configuration.
    if fig.kind != "sweep":
        config_for(fig)
    atomic_write_text(
        folder / "definition.json",
        json.dumps(
            {
                "definition": str(fig.path),
                "profile": profile,
                "overrides": fig.overrides,
                "seeds": fig.seeds,
                "frames": fig.frames,
                "x": list(fig.x_values),
                "variants": fig.variants,
            },
            indent=1,
            default=str,
        ),
    )
    if fig.kind == "sweep":
        shared = Path(store) if store is not None else root.parent / "store"
        return run_paper_sweep(fig, folder, profile, scheduler, report, tables_only, shared)
    if fig.kind == "module":
        return _run_module(fig, folder, profile, report)
    if fig.kind == "flux":
        return _run_flux(fig, folder, profile, report)
    return _run_gains(fig, folder, profile, report)
