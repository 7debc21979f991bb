"""The R an MKID needs behind each prism design of a dispersion study (table + figure).

Part of ``soapy_pwfs dispersion``: for every design of the study and every bin count of
its ``bins`` section, the smallest resolving power that keeps each energy bin's pupils
within the study's ``limit_px`` (:mod:`soapy_pwfs.analysis.bin_registration` has the
model), for bins equal in wavelength and bins of equal offset variation, and the
per-photon bound (bins unlimited).
"""

from __future__ import annotations

import csv
import json
import math
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

from soapy_pwfs.analysis.bin_registration import (
    bin_registration_table,
    per_photon_resolving_power,
)
from soapy_pwfs.analysis.dispersion_study import (
    DispersionStudyConfig,
    design_prism,
    pupil_centre_px,
)

#: Grid step of the spectral integrals, nm (offsets vary by < 0.002 px over it).
GRID_STEP_NM = 0.5


def compute_bin_registration(study: DispersionStudyConfig) -> dict[str, Any]:
    """Rows per design: R needed per (binning, bin count), and the per-photon bound.

    Returns
    -------
    dict
        ``wavelengths_nm``, ``offsets`` {design: px on that grid}, ``rows`` (list of
        dicts: design, binning, n_bins, edges_nm, required_resolving_power, the same at
        500 nm, worst half-width per R), ``per_photon`` {design: R at the reference}.
    """
    from soapy_pwfs.detectors.energy import resolving_power_at
    from soapy_pwfs.optics.dispersion import pupil_offset_px
    from soapy_pwfs.physics.source_spectrum import spectral_shape

    cfg = study.bins
    n = round((cfg.upper_nm - cfg.lower_nm) / GRID_STEP_NM)
    lam = np.linspace(cfg.lower_nm, cfg.upper_nm, n + 1)
    shape = spectral_shape(cfg.spectrum)
    density = np.ones_like(lam) if shape is None else np.asarray(shape(lam), dtype=float)
    to_500 = float(
        resolving_power_at(500.0, 1.0, cfg.reference_wavelength_nm, cfg.resolution_scaling)  # type: ignore[arg-type]
    )
    offsets: dict[str, np.ndarray] = {}
    rows: list[dict[str, Any]] = []
    per_photon: dict[str, float] = {}
    for design in study.designs:
        off = pupil_offset_px(
            design_prism(design),
            lam,
            cfg.centre_wavelength_nm,
            pupil_centre_px(design),
            design.design_wavelength_nm,
        )
        offsets[design.name] = off
        per_photon[design.name] = per_photon_resolving_power(
            lam,
            off,
            study.limit_px,
            cfg.coverage,
            cfg.reference_wavelength_nm,
            cfg.resolution_scaling,
        )
        for row in bin_registration_table(
            lam,
            off,
            density,
            cfg.bin_counts,
            cfg.resolving_powers,
            study.limit_px,
            cfg.coverage,
            cfg.reference_wavelength_nm,
            cfg.resolution_scaling,
        ):
            needed = row["required_resolving_power"]
            row["required_resolving_power_500nm"] = None if needed is None else needed * to_500
            rows.append({"design": design.name, **row})
    return {"wavelengths_nm": lam, "offsets": offsets, "rows": rows, "per_photon": per_photon}


def _shown(value: float | None) -> str:
    if value is None:
        return "none"
    return "inf" if math.isinf(value) else f"{value:.3g}"


def write_bin_registration(
    study: DispersionStudyConfig, result: dict[str, Any], out: Path
) -> list[Path]:
    """``bin_resolving_power.csv``, ``.json`` and ``.png`` in ``out``."""
    from soapy_pwfs.runtime.cache import json_safe

    out.mkdir(parents=True, exist_ok=True)
    table = out / "bin_resolving_power.csv"
    powers = [f"{r:g}" for r in study.bins.resolving_powers]
    with open(table, "w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(
            [
                "design",
                "binning",
                "n_bins",
                "required_R_at_reference",
                "required_R_at_500nm",
                "edges_nm",
            ]
            + [f"worst_half_width_px_R{r}" for r in powers]
        )
        for row in result["rows"]:
            writer.writerow(
                [
                    row["design"],
                    row["binning"],
                    row["n_bins"],
                    _shown(row["required_resolving_power"]),
                    _shown(row["required_resolving_power_500nm"]),
                    " ".join(f"{e:g}" for e in row["edges_nm"]),
                ]
                + [row["worst_half_width_px"][r] for r in powers]
            )
    summary = out / "bin_resolving_power.json"
    summary.write_text(
        json.dumps(
            json_safe(
                {
                    "bins": asdict(study.bins),
                    "limit_px": study.limit_px,
                    "model": "each bin registered at its photons' mean pupil offset; a bin "
                    "passes when `coverage` of its photons land within limit_px of it",
                    "per_photon_resolving_power": result["per_photon"],
                    "rows": result["rows"],
                }
            ),
            indent=2,
            allow_nan=False,
        )
    )
    figure = out / "bin_resolving_power.png"
    plot_bin_registration(study, result, figure)
    return [table, summary, figure]


def plot_bin_registration(study: DispersionStudyConfig, result: dict[str, Any], path: Path) -> None:
    """Per design: worst bin half-width against R, one line per bin count."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from soapy_pwfs.analysis.bin_registration import bin_spread, equal_offset_edges
    from soapy_pwfs.detectors.energy import resolving_power_at
    from soapy_pwfs.physics.source_spectrum import spectral_shape

    cfg = study.bins
    lam = result["wavelengths_nm"]
    designs = list(result["offsets"])
    fig, axes = plt.subplots(
        1, len(designs), figsize=(4.2 * len(designs), 3.6), squeeze=False, sharey=True
    )
    powers = np.logspace(math.log10(3.0), 3.0, 40)
    shape = spectral_shape(cfg.spectrum)
    density = np.ones_like(lam) if shape is None else np.asarray(shape(lam), dtype=float)
    for ax, name in zip(axes[0], designs, strict=True):
        off = result["offsets"][name]
        ax.axhline(study.limit_px, color="k", lw=0.8, ls="--", label=f"{study.limit_px:g} px")
        paper = np.array([10.0, 30.0]) / float(
            resolving_power_at(500.0, 1.0, cfg.reference_wavelength_nm, cfg.resolution_scaling)  # type: ignore[arg-type]
        )
        ax.axvspan(*paper, color="0.9", label="paper's R = 10-30 at 500 nm")
        for n_bins in cfg.bin_counts:
            edges = equal_offset_edges(lam, off, n_bins)
            worst = [
                bin_spread(
                    lam,
                    off,
                    density,
                    edges,
                    r,
                    cfg.reference_wavelength_nm,
                    cfg.resolution_scaling,
                    cfg.coverage,
                ).worst_px
                for r in powers
            ]
            ax.plot(powers, worst, label=f"{n_bins} bins")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_title(f"{name}: per-photon bound R = {result['per_photon'][name]:.3g}", fontsize=9)
        ax.set_xlabel(f"R at {cfg.reference_wavelength_nm:g} nm")
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=7)
    axes[0][0].set_ylabel(f"worst bin: {100 * cfg.coverage:g} % of photons within (px)")
    fig.suptitle(
        f"Pupil registration of energy bins, {cfg.lower_nm:g}-{cfg.upper_nm:g} nm "
        "(bins of equal offset variation)",
        fontsize=10,
    )
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def format_bin_registration(study: DispersionStudyConfig, result: dict[str, Any]) -> list[str]:
    """Terminal lines: the R needed per design and bin count."""
    cfg = study.bins
    lines = [
        f"energy resolution to register every bin within {study.limit_px:g} px "
        f"({100 * cfg.coverage:g} % of its photons), {cfg.lower_nm:g}-{cfg.upper_nm:g} nm, "
        f"R at {cfg.reference_wavelength_nm:g} nm ({cfg.resolution_scaling}); "
        "none = the bins are too wide whatever R:"
    ]
    for name, bound in result["per_photon"].items():
        parts = []
        for binning in ("equal_offset", "equal_width"):
            cells = [
                f"{row['n_bins']}: {_shown(row['required_resolving_power'])}"
                for row in result["rows"]
                if row["design"] == name and row["binning"] == binning
            ]
            parts.append(f"{binning} bins {', '.join(cells)}")
        lines.append(f"  {name:<18} per photon {bound:.3g}; " + "; ".join(parts))
    return lines
