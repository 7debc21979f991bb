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

Every kind writes ``table.csv`` and ``figure.png`` in ``<out>/<profile>/``.
"""

from __future__ import annotations

import csv
import json
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from soapy_pwfs.analysis.figures import magnitude_flux_figure
from soapy_pwfs.analysis.optical_gains import optical_gains, sensitivity_gains
from soapy_pwfs.assembly import plan_from_dict
from soapy_pwfs.cache import atomic_write_text, atomic_writer
from soapy_pwfs.config.loader import (
    apply_override,
    file_name_problem,
    read_config_mapping,
)
from soapy_pwfs.control.integrator import Integrator
from soapy_pwfs.control.reconstructor import svd_control_matrix
from soapy_pwfs.errors import ConfigError
from soapy_pwfs.experiments.sweep import _seed_list, run_sweep
from soapy_pwfs.experiments.sweep_grid import expand_grid
from soapy_pwfs.experiments.sweep_point import _point_config, fingerprint
from soapy_pwfs.experiments.sweep_resume import _finished
from soapy_pwfs.experiments.sweep_store import _store_rows
from soapy_pwfs.experiments.sweep_tables import _relabel
from soapy_pwfs.loop import Simulation
from soapy_pwfs.threads import single_threaded_blas

Report = Callable[[str], None]

KINDS = ("sweep", "module", "flux", "gains")
PROFILE_KEYS = {"x", "seeds", "frames", "set", "variants", "burn_in_frames"}
#: What a sweep figure's horizontal axis shows: the swept value itself, or the total
#: photons per frame over the sensing bands (a sweep over magnitude plotted against
#: flux: the paper's figure 5 is its figure 6's runs on a photon axis).
PLOT_AXES = {"x": "x", "photons_total": "photons_per_frame_total"}


@dataclass(frozen=True)
class PaperFigure:
    """A parsed paper definition for one profile."""

    path: Path
    name: str
    kind: str
    title: str
    config_path: Path
    overrides: dict[str, Any]
    x_key: str | None = None
    x_label: str = ""
    x_log: bool = False
    x_values: tuple[float, ...] = ()
    x_plot: str = "x"
    variants: dict[str, dict[str, Any]] = field(default_factory=dict)
    seeds: int = 1
    frames: int | None = None
    extra: dict[str, Any] = field(default_factory=dict)


def _err(path: Path, key: str, reason: str) -> ConfigError:
    return ConfigError(f"{path.name}: {key}", reason)


def load_paper_figure(
    path: str | Path,
    profile: str = "quick",
    overrides: Mapping[str, Any] | None = None,
    only_variants: Sequence[str] | None = None,
) -> PaperFigure:
    """Read a paper definition and resolve one profile.

    Parameters
    ----------
    path : path
        ``conf/paper/<figure>.yaml``.
    profile : str
        A profile named in the file (``quick`` or ``full``).
    overrides : mapping, optional
        Dotted configuration keys applied after the file's own ``set`` (e.g. to shrink
        a run for a test).
    only_variants : sequence of str, optional
        Run only these of the profile's curves (``--variants``: e.g. to share a
        campaign between two processes or machines).

    Raises
    ------
    ConfigError
        Naming the file and key, before anything runs.
    """
    path = Path(path)
    if not path.exists():
        raise ConfigError("", f"paper definition {path} does not exist")
    spec = read_config_mapping(path)  # strict: a key given twice is refused, naming it
    kind = spec.get("kind")
    if kind not in KINDS:
        raise _err(path, "kind", f"must be one of {list(KINDS)} (got {kind!r})")
    profiles = spec.get("profiles") or {}
    if profile not in profiles:
        raise _err(path, "profiles", f"has no profile {profile!r}; choose from {list(profiles)}")
    prof = profiles[profile] or {}
    unknown = set(prof) - PROFILE_KEYS
    if unknown:
        raise _err(path, f"profiles.{profile}", f"unknown keys {sorted(unknown)}")
    config_path = (path.parent / spec.get("config", "")).resolve()
    if not config_path.is_file():
        raise _err(path, "config", f"base configuration {config_path} does not exist")
    merged = {**(spec.get("set") or {}), **(prof.get("set") or {}), **dict(overrides or {})}
    all_variants = spec.get("variants") or {}
    chosen = prof.get("variants", list(all_variants))
    missing = [v for v in chosen if v not in all_variants]
    if missing:
        raise _err(path, f"profiles.{profile}.variants", f"not defined: {missing}")
    if only_variants:
        absent = [v for v in only_variants if v not in chosen]
        if absent:
            raise ConfigError(
                "--variants", f"{absent} are not curves of {path.name} ({profile}): {chosen}"
            )
        chosen = [v for v in chosen if v in only_variants]
    x = spec.get("x") or {}
    x_values = tuple(float(v) for v in prof.get("x", x.get("values", ())))
    if kind == "sweep" and (not x.get("key") or not x_values):
        raise _err(path, "x", "a sweep needs x.key and x values (x.values or profiles.*.x)")
    x_plot = str(x.get("plot", "x"))
    if x_plot not in PLOT_AXES:
        raise _err(path, "x.plot", f"must be one of {list(PLOT_AXES)} (got {x_plot!r})")
    extra = {k: v for k, v in spec.items() if k not in {"set", "profiles", "variants", "x"}}
    if "burn_in_frames" in prof and "loop.burn_in_frames" not in (overrides or {}):
        merged["loop.burn_in_frames"] = prof["burn_in_frames"]
    frames = prof.get("frames")
    if overrides and "loop.frames" in overrides:  # the caller's frames win over the profile's
        frames = int(overrides["loop.frames"])
    name = str(spec.get("name", path.stem))
    problem = file_name_problem(name)
    if problem:  # it names the folder runs/paper/NAME
        raise _err(path, "name", f"{problem} (got {name!r})")
    return PaperFigure(
        path=path,
        name=name,
        kind=kind,
        title=str(spec.get("title", path.stem)),
        config_path=config_path,
        overrides=merged,
        x_key=x.get("key"),
        x_label=str(x.get("label", x.get("key", ""))),
        x_log=bool(x.get("log", False)),
        x_values=x_values,
        x_plot=x_plot,
        variants={v: dict(all_variants[v] or {}) for v in chosen},
        seeds=int(prof.get("seeds", 1)),
        frames=frames,
        extra=extra,
    )


def _base_dict(fig: PaperFigure) -> dict:
    data = read_config_mapping(fig.config_path)
    for key, value in fig.overrides.items():
        apply_override(data, key, value)
    return data


def sweep_variants(fig: PaperFigure) -> dict[str, dict[str, Any]]:
    """One sweep variant per (curve, x value), named ``curve@x``.

    In the order they run: x by x as the profile lists them (coarse to fine in the
    full profiles), every curve at each x, so a campaign cut short has every curve
    over the whole range, coarsely, rather than some curves complete and others absent.
    """
    out = {}
    for x in fig.x_values:
        for name, body in fig.variants.items():
            body = dict(body)
            share = float(body.pop("photon_share", 1.0))
            value: Any = x
            if fig.x_key == "photometry.photons_per_frame":
                value = [x * share]
            out[f"{name}@{x:g}"] = {**body, fig.x_key: value}
    return out


def _write_csv(path: Path, rows: list[dict]) -> None:
    keys = list(dict.fromkeys(k for r in rows for k in r))
    with atomic_writer(path, "w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=keys)
        writer.writeheader()
        writer.writerows(rows)


def sweep_table(rows: list[dict]) -> list[dict]:
    """Mean and spread over seeds of each (curve, x) from sweep result rows."""
    groups: dict[tuple[str, float], list[dict]] = {}
    for row in rows:
        curve, _, x = str(row["variant"]).rpartition("@")
        groups.setdefault((curve, float(x)), []).append(row)
    table = []
    for (curve, x), members in sorted(groups.items()):
        s = np.array([m["long_exposure_strehl"] for m in members])
        photons = [float(p) for p in members[0]["photons_per_frame"]]
        halves = [m.get("long_exposure_strehl_halves") for m in members]
        half_diff = [abs(h[1] - h[0]) for h in halves if h]
        table.append(
            {
                "curve": curve,
                "x": x,
                "n_seeds": len(members),
                "strehl_mean": round(float(s.mean()), 5),
                "strehl_std": round(float(s.std()), 5),
                "strehl_min": round(float(s.min()), 5),
                "strehl_max": round(float(s.max()), 5),
                "residual_rms_nm": round(
                    float(np.mean([m["residual_rms_nm"] for m in members])), 2
                ),
                "residual_rms_nm_last10pct": round(
                    float(np.mean([m.get("residual_rms_nm_last10pct", np.nan) for m in members])),
                    2,
                ),
                "strehl_halves_absdiff_mean": (
                    round(float(np.mean(half_diff)), 5) if half_diff else ""
                ),
                "photons_per_frame_per_band": ";".join(f"{p:.4g}" for p in photons),
                "photons_per_frame_total": float(f"{sum(photons):.4g}"),
                "frames": members[0].get("frames"),
                "seconds_per_frame": round(
                    float(np.mean([m["seconds_per_frame"] for m in members])), 5
                ),
            }
        )
    return table


def _plot_sweep(fig: PaperFigure, table: list[dict], png: Path, profile: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    f, ax = plt.subplots(figsize=(6.4, 4.2))
    column = PLOT_AXES[fig.x_plot]
    n_full = max(r["n_seeds"] for r in table)
    for curve in dict.fromkeys(r["curve"] for r in table):
        rows = [r for r in table if r["curve"] == curve]
        x = np.array([r[column] for r in rows])
        y = np.array([r["strehl_mean"] for r in rows])
        lo = y - np.array([r["strehl_min"] for r in rows])
        hi = np.array([r["strehl_max"] for r in rows]) - y
        bars = ax.errorbar(x, y, yerr=[lo, hi], marker="o", ms=3, capsize=2, label=curve)
        # a campaign in progress: points that do not have every atmosphere yet, hollow
        partial = np.array([r["n_seeds"] < n_full for r in rows])
        if partial.any():
            ax.plot(x[partial], y[partial], "o", ms=6, mfc="white", color=bars[0].get_color())
    if fig.x_log:
        ax.set_xscale("log")
    ax.set_xlabel(fig.x_label)
    ax.set_ylabel("long-exposure Strehl at 1650 nm")
    ax.set_ylim(0, 1)
    ax.grid(alpha=0.3)
    frames = table[0]["frames"]
    hollow = "; hollow: fewer so far" if any(r["n_seeds"] < n_full for r in table) else ""
    ax.set_title(
        f"{fig.title}\n({profile} profile: {n_full} atmosphere(s), {frames} frames; "
        f"bars: range{hollow})",
        fontsize=9,
    )
    ax.legend(fontsize=7)
    f.tight_layout()
    f.savefig(png, dpi=90)
    plt.close(f)


def paper_sweep_points(fig: PaperFigure) -> dict[str, tuple[str, Any]]:
    """Every run of a sweep figure: fingerprint -> (curve, resolved configuration).

    Two definitions whose runs have the same fingerprint share them through the store
    (:func:`run_paper_figure`); this is how the cost of a campaign is counted.
    """
    base = _base_dict(fig)
    points = expand_grid({}, sweep_variants(fig), _seed_list(base, fig.seeds))
    out = {}
    for point in points:
        config = _point_config(base, point, fig.frames)
        curve = str(dict(point.labels)["variant"]).rpartition("@")[0]
        out[fingerprint(config)] = (curve, config)
    return out


def finished_rows(
    fig: PaperFigure, sweep_dir: Path, store: Path | None, report: Report | None = None
) -> list[dict]:
    """The finished runs of a sweep figure, from its folder or else the shared store.

    A damaged point or stored run is reported through ``report`` (by name, one line)
    and left out of the table, never tabulated silently.
    """
    report = report or (lambda line: None)
    base = _base_dict(fig)
    points = expand_grid({}, sweep_variants(fig), _seed_list(base, fig.seeds))
    fate = "not tabulated: run the figure without --tables-only to recompute it"
    here = _finished(sweep_dir, report, fate)
    shared = _store_rows(store, report, fate) if store is not None else {}
    rows = []
    for point in points:
        fp = fingerprint(_point_config(base, point, fig.frames))
        row = here.get(point.point_id)
        if row is not None and row.get("fingerprint") == fp:
            rows.append(row)
        elif fp in shared:
            rows.append(_relabel(shared[fp], point))
    return rows


def _run_sweep(
    fig: PaperFigure,
    out: Path,
    profile: str,
    scheduler: str,
    report: Report,
    tables_only: bool = False,
    store: Path | None = None,
):

    if tables_only:
        # What the finished points of a running or interrupted sweep say so far.
        rows = finished_rows(fig, out / "sweep", store, report)
        if not rows:
            raise ConfigError(str(out), "no finished point yet: run the figure first")
        report(f"{len(rows)} finished runs of {len(sweep_variants(fig)) * fig.seeds}")
        table = sweep_table(rows)
        _write_csv(out / "table.csv", table)
        _plot_sweep(fig, table, out / "figure.png", profile)
        return [out / "table.csv", out / "figure.png"]
    base = out / "base.yaml"
    atomic_write_text(base, yaml.safe_dump(_base_dict(fig), sort_keys=False))
    rows = run_sweep(
        base,
        {},
        seeds=fig.seeds,
        out_dir=out / "sweep",
        frames=fig.frames,
        variants=sweep_variants(fig),
        scheduler=scheduler,
        progress=report,
        store=store,
    )
    table = sweep_table(rows)
    _write_csv(out / "table.csv", table)
    _plot_sweep(fig, table, out / "figure.png", profile)
    return [out / "table.csv", out / "figure.png"]


def _config_for(fig: PaperFigure, extra: Mapping[str, Any] | None = None):
    data = _base_dict(fig)
    for key, value in (extra or {}).items():
        apply_override(data, key, value)
    if fig.frames is not None:
        apply_override(data, "loop.frames", int(fig.frames))
    return plan_from_dict(data).config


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
    config = _config_for(fig)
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
    _write_csv(out / "table.csv", rows)
    return [out / "table.csv", out / "figure.png"]


def _run_flux(fig: PaperFigure, out: Path, profile: str, report: Report):

    config = _config_for(fig)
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
    config = _config_for(fig)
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
    _write_csv(out / "table.csv", rows)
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
    folder = root / profile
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
        _config_for(fig)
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
        return _run_sweep(fig, folder, profile, scheduler, report, tables_only, shared)
    if fig.kind == "module":
        return _run_module(fig, folder, profile, report)
    if fig.kind == "flux":
        return _run_flux(fig, folder, profile, report)
    return _run_gains(fig, folder, profile, report)
