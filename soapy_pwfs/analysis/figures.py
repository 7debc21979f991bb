"""Figures of a run: Strehl and residual over time, PSF, WFS frames, singular values."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # figures are files; never open a window
import matplotlib.pyplot as plt
import numpy as np

from soapy_pwfs.assembly.flux import photons_per_band
from soapy_pwfs.assembly.spectrum import source_spectrum_table
from soapy_pwfs.runtime.cache import atomic_writer


def save_and_close(fig, path: Path) -> None:
    path = Path(path)
    try:
        with atomic_writer(path) as handle:  # a failed write leaves no temporary behind
            kind = path.suffix.lstrip(".") or "png"
            fig.savefig(handle, format=kind, dpi=110, bbox_inches="tight")
    finally:
        plt.close(fig)


def run_figures(out_dir: Path, components, result) -> list[Path]:
    """Write the standard PNG figures of a closed-loop run; return their paths."""
    cfg = components.config
    burn = cfg.loop.burn_in_frames
    paths = []
    frames = np.arange(len(result.strehl))

    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(7, 5.5), sharex=True)
    ax1.plot(frames, result.strehl, lw=0.8)
    ax1.axvline(burn, color="grey", ls=":", label="burn-in")
    ax1.axhline(
        result.long_exposure_strehl,
        color="C3",
        ls="--",
        label=f"long exposure {result.long_exposure_strehl:.3f}",
    )
    ax1.set_ylabel(f"Strehl at {cfg.science.wavelength_nm:g} nm")
    ax1.set_ylim(0, 1)
    ax1.legend(loc="lower right")
    ax2.plot(frames, result.residual_rms_nm, lw=0.8, color="C1")
    ax2.set_yscale("log")
    ax2.set_ylabel("residual RMS [nm]")
    ax2.set_xlabel("frame")
    bands = ", ".join(f"{w:g}" for w in cfg.wfs.wavelengths_nm)
    ax1.set_title(
        f"{cfg.name}: {cfg.control.scheme} scheme, bands {bands} nm, "
        f"mag {cfg.photometry.magnitude:g}"
    )
    paths.append(out_dir / "strehl_vs_time.png")
    save_and_close(fig, paths[-1])

    psf = result.long_exposure_psf
    if psf.size:
        fig, ax = plt.subplots(figsize=(5, 4.2))
        c = psf.shape[0] // 2
        half = min(c, 20 * cfg.science.padding)
        crop = psf[c - half : c + half, c - half : c + half]
        extent = [-half / cfg.science.padding, half / cfg.science.padding] * 2
        im = ax.imshow(
            np.log10(np.maximum(crop, 1e-6)),
            extent=extent,
            origin="lower",
            cmap="inferno",
            vmin=-5,
            vmax=0,
        )
        fig.colorbar(im, ax=ax, label="log10 intensity / perfect peak")
        ax.set_xlabel(f"lambda/D at {cfg.science.wavelength_nm:g} nm")
        ax.set_ylabel(f"lambda/D at {cfg.science.wavelength_nm:g} nm")
        ax.set_title(
            f"Long-exposure PSF at {cfg.science.wavelength_nm:g} nm, "
            f"Strehl {result.long_exposure_strehl:.3f}"
        )
        paths.append(out_dir / "psf_long_exposure.png")
        save_and_close(fig, paths[-1])

    last = result.last_frames
    if last.ndim == 3:
        n = last.shape[0]
        fig, axes = plt.subplots(1, n, figsize=(4.4 * n, 3.6), squeeze=False)
        labels = (
            [f"{w:g} nm" for w in cfg.wfs.wavelengths_nm]
            if n == len(cfg.wfs.wavelengths_nm)
            else ["all bands"]
        )
        for ax, frame, label in zip(axes[0], last, labels, strict=False):
            im = ax.imshow(frame, origin="lower", cmap="viridis")
            ax.set_title(f"WFS frame {label}")
            ax.set_xlabel("detector x [px]")
            ax.set_ylabel("detector y [px]")
            fig.colorbar(im, ax=ax, fraction=0.046, label="counts")
        fig.tight_layout()
        paths.append(out_dir / "wfs_frames.png")
        save_and_close(fig, paths[-1])

    s = components.control.singular_values
    fig, ax = plt.subplots(figsize=(6, 3.6))
    ax.semilogy(s / s[0], ".", ms=3)
    if components.control.n_removed:
        ax.axvline(
            len(s) - components.control.n_removed - 0.5,
            color="C3",
            ls="--",
            label=f"{components.control.n_removed} removed",
        )
        ax.legend()
    ax.set_xlabel("singular value index")
    ax.set_ylabel("s / s_max")
    ax.set_title("Interaction matrix singular values")
    paths.append(out_dir / "singular_values.png")
    save_and_close(fig, paths[-1])
    return paths


def compare_runs(run_dirs: list[Path], out: Path, smooth: int = 50) -> Path:
    """Residual RMS and Strehl against frame for several run folders on one figure."""
    import json

    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    kernel = np.ones(smooth) / smooth
    for run in run_dirs:
        run = Path(run)
        with np.load(run / "telemetry.npz") as data:
            rms, strehl = data["residual_rms_nm"], data["strehl"]
        summary = json.loads((run / "summary.json").read_text())
        long_exposure = summary.get("long_exposure_strehl")
        # null: the run stopped during burn-in and has no long exposure
        label = (
            f"{run.name} (S={long_exposure:.3f})" if isinstance(long_exposure, float) else run.name
        )
        frames = np.arange(len(rms))
        if len(rms) > 2 * smooth:
            ax1.plot(frames[smooth - 1 :], np.convolve(rms, kernel, "valid"), label=label)
            ax2.plot(frames[smooth - 1 :], np.convolve(strehl, kernel, "valid"), label=label)
        else:
            ax1.plot(frames, rms, label=label)
            ax2.plot(frames, strehl, label=label)
    ax1.set_yscale("log")
    ax1.set_ylabel(f"residual RMS [nm] ({smooth}-frame mean)")
    ax2.set_ylabel("Strehl")
    ax2.set_xlabel("frame")
    ax2.set_ylim(0, 1)
    ax1.legend(fontsize=8)
    ax1.grid(alpha=0.3)
    ax2.grid(alpha=0.3)
    save_and_close(fig, Path(out))
    return Path(out)


def magnitude_flux_figure(config, out_dir: Path, magnitudes=None) -> list[Path]:
    """The paper's "magnitude vs detected flux" conversion for a configuration.

    Writes ``magnitude_flux.csv`` (magnitude, photons per frame per band) and
    ``magnitude_flux.png``.
    """
    from dataclasses import replace

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    mags = np.arange(0.0, 16.5, 0.5) if magnitudes is None else np.asarray(magnitudes)
    rows = []
    for m in mags:
        cfg = replace(
            config,
            photometry=replace(config.photometry, magnitude=float(m), photons_per_frame=None),
        )
        rows.append(photons_per_band(cfg, source_spectrum_table(cfg)))
    table = np.array(rows)
    waves = config.wfs.wavelengths_nm
    csv_path = out_dir / "magnitude_flux.csv"
    header = "magnitude," + ",".join(f"photons_per_frame_{w:g}nm" for w in waves)
    np.savetxt(
        csv_path,
        np.column_stack([mags, table]),
        delimiter=",",
        header=header,
        comments="",
        fmt="%.6g",
    )
    fig, ax = plt.subplots(figsize=(6.5, 4.2))
    for i, w in enumerate(waves):
        ax.semilogy(mags, table[:, i], label=f"{w:g} nm")
    ax.semilogy(mags, table.sum(axis=1), "k--", label="all bands")
    ax.set_xlabel(f"guide star magnitude ({config.photometry.reference_band})")
    ax.set_ylabel(f"photons per frame at the WFS ({config.loop.frame_rate_hz:g} Hz)")
    ax.set_title(f"{config.photometry.model} photometry, D = {config.telescope.diameter_m:g} m")
    ax.grid(alpha=0.3, which="both")
    ax.legend()
    png = out_dir / "magnitude_flux.png"
    save_and_close(fig, png)
    return [csv_path, png]
