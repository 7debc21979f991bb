"""Chromatic pupil offset versus wavelength for pyramid designs (``soapy_pwfs dispersion``).

The paper's "Optical dispersion" figure from glass data: for each design and central
(calibration) wavelength, the pupil offset in detector px over 0.4-2.2 um, the +-0.1 px
band, and the usable bandwidth (the contiguous range around the centre inside the band).
The designs are representative thin-prism models, not the Zemax designs of the paper.
"""

from __future__ import annotations

import csv
import json
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from soapy_pwfs.config.schema import spec
from soapy_pwfs.errors import ConfigError, ParameterError


@dataclass(frozen=True)
class PrismDesignConfig:
    """One pyramid design: prism glasses and the pupil layout on the detector."""

    name: str = spec("design", "Label in the table and figure.")
    glasses: tuple[str, ...] = spec(
        ("CaF2", "N-F2"), "One glass (single pyramid) or crown then flint (double pyramid)."
    )
    design_wavelength_nm: float = spec(
        1200.0, "Where the prism gives the nominal layout (double: achromatic there).", "nm", gt=0
    )
    pupil_px: float = spec(250.0, "Detector pixels across each pupil image.", "px", gt=0)
    pupil_gap_px: float = spec(
        25.0, "Gap between adjacent pupil images (edge to edge).", "px", ge=0
    )
    pixel_pitch_um: float = spec(
        24.0, "Detector pixel pitch (sets the prism angles only).", "um", gt=0
    )
    relay_focal_length_mm: float = spec(
        100.0, "Focal length of the camera lens imaging the pupils (angles only).", "mm", gt=0
    )
    note: str = spec("", "Free text shown in the JSON summary (what the design stands for).")


@dataclass(frozen=True)
class BinRegistrationConfig:
    """The energy resolution needed to register each energy bin's pupils (issue 20)."""

    lower_nm: float = spec(450.0, "Shortest sensed wavelength (the filter's edge).", "nm", gt=0)
    upper_nm: float = spec(1800.0, "Longest sensed wavelength.", "nm", gt=0)
    bin_counts: tuple[int, ...] = spec(
        (2, 3, 5, 8, 12), "Numbers of contiguous energy bins across the range.", "", ge=1, le=200
    )
    resolving_powers: tuple[float, ...] = spec(
        (5.0, 10.0, 20.0, 30.0, 50.0, math.inf),
        "Resolving powers (at reference_wavelength_nm) of the table's spread columns.",
        "",
        gt=0,
    )
    reference_wavelength_nm: float = spec(
        1000.0,
        "Where the resolving power is quoted (as detector.reference_wavelength_nm).",
        "nm",
        gt=0,
    )
    resolution_scaling: str = spec(
        "constant_energy_width",
        "R against wavelength, as detector.resolution_scaling.",
        "",
        choices=("constant_energy_width", "constant_R", "fano"),
    )
    coverage: float = spec(
        0.95, "Share of a bin's photons that must land within limit_px.", "", gt=0, lt=1
    )
    spectrum: str = spec(
        "stellar", "Photon spectrum across the range.", "", choices=("stellar", "equal")
    )
    centre_wavelength_nm: float = spec(
        1000.0, "Where the offsets are zero (any value: each bin registers its own).", "nm", gt=0
    )


@dataclass(frozen=True)
class DispersionStudyConfig:
    """Designs, central wavelengths and the wavelength grid of the study."""

    designs: tuple[PrismDesignConfig, ...] = spec((PrismDesignConfig(),), "Designs to compare.")
    centre_wavelengths_nm: tuple[float, ...] = spec(
        (450.0, 600.0, 800.0), "Calibration (zero-offset) wavelengths.", "nm", gt=0
    )
    wavelength_min_nm: float = spec(400.0, "Shortest wavelength of the grid.", "nm", gt=0)
    wavelength_max_nm: float = spec(2200.0, "Longest wavelength of the grid.", "nm", gt=0)
    wavelength_step_nm: float = spec(2.0, "Grid step.", "nm", gt=0)
    limit_px: float = spec(0.1, "Pupil offset limit (the paper: +-0.1 px).", "px", gt=0)
    bins: BinRegistrationConfig = field(
        default_factory=BinRegistrationConfig,
        metadata={"doc": "Energy bins of an MKID behind each design: the R needed.", "unit": ""},
    )


def load_study(path: str | Path) -> DispersionStudyConfig:
    """Read and check a study YAML (errors name the key)."""
    from soapy_pwfs.config.loader import build_section, read_config_mapping
    from soapy_pwfs.config.schema import SimulationConfig

    path = Path(path)
    data = read_config_mapping(path)
    simulation_sections = set(data) & set(SimulationConfig.__dataclass_fields__)
    if simulation_sections and "designs" not in data:
        raise ConfigError(
            "",
            f"{path} is a simulation configuration ({', '.join(sorted(simulation_sections))}); "
            "'soapy_pwfs dispersion' takes a study of prism designs such as "
            "conf/dispersion/designs.yaml",
        )
    study = build_section(DispersionStudyConfig, data)
    if study.wavelength_max_nm <= study.wavelength_min_nm:
        raise ConfigError("wavelength_max_nm", "must be larger than wavelength_min_nm")
    for c in study.centre_wavelengths_nm:
        if not study.wavelength_min_nm <= c <= study.wavelength_max_nm:
            raise ConfigError(
                "centre_wavelengths_nm", f"{c:g} nm is outside the wavelength grid; widen it"
            )
    if study.bins.upper_nm <= study.bins.lower_nm:
        raise ConfigError("bins.upper_nm", "must be larger than bins.lower_nm")
    names = [d.name for d in study.designs]
    if len(set(names)) != len(names):
        raise ConfigError("designs", f"design names must be unique (got {names})")
    for i, design in enumerate(study.designs):
        try:
            design_prism(design).deviation_rad(wavelength_grid_nm(study))
        except ParameterError as exc:
            key = "glasses" if exc.parameter == "glass" or exc.parameter == "glasses" else ""
            raise ConfigError(f"designs[{i}].{key or 'glasses'}", exc.reason) from None
    return study


def wavelength_grid_nm(study: DispersionStudyConfig) -> np.ndarray:
    """Wavelength grid of the study, nm."""
    n = round((study.wavelength_max_nm - study.wavelength_min_nm) / study.wavelength_step_nm)
    return np.linspace(study.wavelength_min_nm, study.wavelength_max_nm, n + 1)


def pupil_centre_px(design: PrismDesignConfig) -> float:
    """Axis-to-pupil-centre distance along x, px (half the centre-to-centre separation)."""
    return 0.5 * (design.pupil_px + design.pupil_gap_px)


def design_prism(design: PrismDesignConfig):
    """The thin prism of a design, with the deviation its layout needs."""
    from soapy_pwfs.optics.dispersion import double_prism, required_deviation_rad, single_prism

    deviation = required_deviation_rad(
        pupil_centre_px(design), design.pixel_pitch_um, design.relay_focal_length_mm
    )
    if len(design.glasses) == 1:
        return single_prism(design.glasses[0], deviation, design.design_wavelength_nm)
    if len(design.glasses) == 2:
        return double_prism(*design.glasses, deviation, design.design_wavelength_nm)
    raise ParameterError("glasses", f"give one or two glasses (got {list(design.glasses)})")


def compute_study(study: DispersionStudyConfig) -> dict[str, Any]:
    """Offsets on the grid and the usable band of every (design, centre).

    Returns
    -------
    dict
        ``wavelengths_nm`` (grid), ``offsets`` {design: {centre: array px}}, ``summary``
        (list of dicts: design, centre, usable band edges and width, prism angles).
    """
    from soapy_pwfs.optics.dispersion import pupil_offset_px, usable_band_nm

    lam = wavelength_grid_nm(study)
    offsets: dict[str, dict[float, np.ndarray]] = {}
    summary = []
    for design in study.designs:
        prism = design_prism(design)
        h = pupil_centre_px(design)
        offsets[design.name] = {}
        for centre in study.centre_wavelengths_nm:
            off = pupil_offset_px(prism, lam, centre, h, design.design_wavelength_nm)
            offsets[design.name][centre] = off
            lo, hi = usable_band_nm(lam, off, centre, study.limit_px)
            summary.append(
                {
                    "design": design.name,
                    "prism": prism.label,
                    "centre_wavelength_nm": centre,
                    "usable_min_nm": round(lo, 1),
                    "usable_max_nm": round(hi, 1),
                    "usable_width_nm": round(hi - lo, 1),
                    "usable_fraction_of_centre": round((hi - lo) / centre, 4),
                    "limited_by_grid": bool(lo <= lam[0] or hi >= lam[-1]),
                    "max_abs_offset_px_on_grid": round(float(np.max(np.abs(off))), 4),
                    "angles_deg": [round(math.degrees(a), 4) for a in prism.angles_rad],
                    "pupil_centre_px": h,
                    "design_wavelength_nm": design.design_wavelength_nm,
                    "note": design.note,
                }
            )
    return {"wavelengths_nm": lam, "offsets": offsets, "summary": summary}


def write_study(study: DispersionStudyConfig, result: dict[str, Any], out: Path) -> list[Path]:
    """Write the offset table (CSV), the usable bands (CSV + JSON) and the figure (PNG)."""
    from soapy_pwfs.runtime.cache import json_safe

    out.mkdir(parents=True, exist_ok=True)
    lam = result["wavelengths_nm"]
    table = out / "dispersion_offsets.csv"
    with open(table, "w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(["design", "centre_wavelength_nm", "wavelength_nm", "offset_px"])
        for name, per_centre in result["offsets"].items():
            for centre, off in per_centre.items():
                for w, o in zip(lam, off, strict=True):
                    writer.writerow([name, f"{centre:g}", f"{w:g}", f"{o:.5f}"])
    bands = out / "dispersion_usable_band.csv"
    keys = [k for k in result["summary"][0] if k not in ("angles_deg", "note")]
    with open(bands, "w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=keys, extrasaction="ignore")
        writer.writeheader()
        writer.writerows(result["summary"])
    summary = out / "dispersion_summary.json"
    summary.write_text(
        json.dumps(
            {
                "study": json_safe(asdict(study)),
                "model": "thin prism, paraxial, achromatic relay, telecentric beam; "
                "offset along x (and y) of each pupil image, detector px",
                "usable_bands": result["summary"],
            },
            indent=2,
        )
    )
    figure = out / "dispersion_offsets.png"
    plot_study(study, result, figure)
    return [table, bands, summary, figure]


def plot_study(study: DispersionStudyConfig, result: dict[str, Any], path: Path) -> None:
    """One panel per design: offset vs wavelength per centre, +-limit band shaded."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    lam = result["wavelengths_nm"] * 1e-3
    designs = list(result["offsets"])
    fig, axes = plt.subplots(
        1, len(designs), figsize=(4.2 * len(designs), 3.6), squeeze=False, sharey=True
    )
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    rows = {(r["design"], r["centre_wavelength_nm"]): r for r in result["summary"]}
    for ax, name in zip(axes[0], designs, strict=True):
        ax.axhspan(-study.limit_px, study.limit_px, color="0.85", label=f"±{study.limit_px:g} px")
        for i, (centre, off) in enumerate(result["offsets"][name].items()):
            row = rows[(name, centre)]
            colour = colours[i % len(colours)]
            ax.plot(
                lam,
                off,
                color=colour,
                label=f"{centre:g} nm: {row['usable_min_nm']:.0f}-{row['usable_max_nm']:.0f} nm",
            )
            ax.plot(
                [row["usable_min_nm"] * 1e-3, row["usable_max_nm"] * 1e-3],
                [study.limit_px * (1.4 + 0.5 * i)] * 2,
                color=colour,
                lw=3,
            )
        prism = rows[(name, study.centre_wavelengths_nm[0])]["prism"]
        ax.set_title(f"{name} ({prism})", fontsize=9)
        ax.set_xlabel("wavelength (µm)")
        ax.set_ylim(-1.0, 1.0)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="lower right")
    axes[0][0].set_ylabel("pupil offset along x and y (detector px)")
    fig.suptitle("Chromatic pupil offset (thin-prism model; bars: usable band)", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def format_summary(result: dict[str, Any], limit_px: float) -> list[str]:
    """Lines for the terminal: usable bandwidth per design and centre."""
    lines = [f"usable bandwidth (|pupil offset| <= {limit_px:g} px):"]
    for r in result["summary"]:
        edge = " (grid edge)" if r["limited_by_grid"] else ""
        lines.append(
            f"  {r['design']:<18} {r['prism']:<12} centre {r['centre_wavelength_nm']:6g} nm: "
            f"{r['usable_min_nm']:7.1f}-{r['usable_max_nm']:7.1f} nm = {r['usable_width_nm']:6.1f}"
            f" nm ({100 * r['usable_fraction_of_centre']:.1f} % of centre){edge}"
        )
    return lines
