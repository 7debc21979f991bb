"""What energy resolution buys a broadband MKID pyramid (issue 20, the study).

A study (``conf/broadband/energy_resolution.yaml``) names a base configuration, the
reference a CCD reading the same optics (one spectrum-weighted image), MKID energy
binnings of the same wavelength channels, resolving powers and reconstruction schemes.
Every variant reads the *same light* differently, so all their interaction matrices come
from one optics pass (:mod:`soapy_pwfs.assembly.shared_calibration`).

The figure of merit computed here is the **noise-equivalent magnitude gain** over the
CCD: with photon noise only (an MKID has no read noise, and neither has the CCD of the
comparison, so only the use of the photons differs), the modal noise variance of a
reconstructor scales as 1 / photons; a sensor whose noise variance is ``sigma2`` at the
flux where the CCD's is ``sigma2_ccd`` reaches the CCD's noise with
``sigma2 / sigma2_ccd`` times its photons, i.e. ``2.5 log10(sigma2_ccd / sigma2)``
magnitudes fainter. The noise variance is the photon noise of the flat-wavefront frames
propagated through the variant's own control matrix (its band confusion, QE and scheme),
summed over the corrected modes. Closed loops of selected variants check it (the
``loops`` section; ``soapy_pwfs energy-resolution ... --loops``, run by
:mod:`soapy_pwfs.experiments.energy_resolution_loops`).
"""

from __future__ import annotations

import itertools
import json
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from soapy_pwfs.assembly.build import build
from soapy_pwfs.assembly.plan import plan_from_dict
from soapy_pwfs.assembly.shared_calibration import calibrate_together
from soapy_pwfs.config.loader import apply_override, read_config_mapping
from soapy_pwfs.config.schema import SimulationConfig
from soapy_pwfs.errors import ConfigError

Report = Callable[[str], None]

#: Label of the reference every gain is counted against.
REFERENCE = "ccd"


@dataclass(frozen=True)
class EnergyResolutionStudy:
    """A study definition (see ``conf/broadband/energy_resolution.yaml``).

    Attributes
    ----------
    base : pathlib.Path
        The configuration every variant starts from.
    overrides : dict
        Dotted key -> value applied to the base first (every variant).
    reference : dict
        Overrides that make the reference CCD.
    layouts : dict
        Binning name -> overrides placing the MKID's energy bins over the same channels.
    resolving_powers : list of float
        MKID R at the detector's reference wavelength (``inf``: perfect energies).
    schemes : list of str
        Reconstruction schemes of the MKID variants.
    extra : dict
        Further named variants (label -> overrides), e.g. the monochromatic model.
    loops : dict
        ``variants`` (labels), ``magnitudes``, ``seeds``, ``frames`` of the closed loops.
    """

    base: Path
    overrides: dict[str, Any]
    reference: dict[str, Any]
    layouts: dict[str, dict[str, Any]]
    resolving_powers: list[float]
    schemes: list[str]
    extra: dict[str, dict[str, Any]] = field(default_factory=dict)
    loops: dict[str, Any] = field(default_factory=dict)


_KEYS = {"base", "set", "reference", "layouts", "resolving_powers", "schemes", "extra", "loops"}


def load_study(path: str | Path) -> EnergyResolutionStudy:
    """Read and check a study YAML (every variant is resolved before anything runs)."""
    path = Path(path)
    # the strict reader: a key given twice, YAML 1.1 octal and the like are refused
    data = read_config_mapping(path)
    unknown = set(data) - _KEYS
    if unknown:
        raise ConfigError(sorted(unknown)[0], f"is not a study key; the keys are {sorted(_KEYS)}")
    for key in ("base", "reference", "layouts", "resolving_powers", "schemes"):
        if key not in data:
            raise ConfigError(key, f"is missing from the study {path}")
    powers = [_resolving_power(v) for v in data["resolving_powers"]]
    study = EnergyResolutionStudy(
        base=(path.parent / data["base"]).resolve(),
        overrides=dict(data.get("set") or {}),
        reference=dict(data["reference"]),
        layouts={k: dict(v or {}) for k, v in data["layouts"].items()},
        resolving_powers=powers,
        schemes=list(data["schemes"]),
        extra={k: dict(v or {}) for k, v in (data.get("extra") or {}).items()},
        loops=dict(data.get("loops") or {}),
    )
    labels = variant_overrides(study)
    if study.loops and not (study.loops.get("variants") and study.loops.get("magnitudes")):
        raise ConfigError("loops", "needs variants and magnitudes (or leave the section out)")
    for label in study.loops.get("variants", []):
        if label not in labels:
            raise ConfigError(
                "loops.variants", f"{label!r} is not a variant; the variants are {list(labels)}"
            )
    return study


def _resolving_power(value: Any) -> float:
    try:
        number = float(str(value).lstrip(".") if str(value).lower() == ".inf" else value)
    except (TypeError, ValueError):
        raise ConfigError("resolving_powers", f"must be numbers or .inf (got {value!r})") from None
    if not number > 0:
        raise ConfigError("resolving_powers", f"must be > 0 or .inf (got {value!r})")
    return number


def _r_label(r: float) -> str:
    return "Rinf" if math.isinf(r) else f"R{r:g}"


def variant_overrides(study: EnergyResolutionStudy) -> dict[str, dict[str, Any]]:
    """Label -> overrides (beyond the study's ``set``) of every variant, reference first."""
    out: dict[str, dict[str, Any]] = {REFERENCE: dict(study.reference)}
    for layout, placing in study.layouts.items():
        for scheme in study.schemes:
            for r in study.resolving_powers:
                out[f"{layout}_{_r_label(r)}_{scheme}"] = {
                    **placing,
                    "detector.resolving_power": r,
                    "control.scheme": scheme,
                }
    out.update(study.extra)
    return out


def variant_configs(
    study: EnergyResolutionStudy, magnitude: float | None = None
) -> dict[str, SimulationConfig]:
    """Resolved configuration of every variant (``magnitude``: photometry.magnitude)."""
    base = read_config_mapping(study.base)
    for key, value in study.overrides.items():
        apply_override(base, key, value)
    configs = {}
    for label, overrides in variant_overrides(study).items():
        data = json.loads(json.dumps(base))
        for key, value in overrides.items():
            apply_override(data, key, value)
        if magnitude is not None:
            apply_override(data, "photometry.magnitude", magnitude)
        data["name"] = f"{data.get('name', 'study')}_{label}"
        configs[label] = plan_from_dict(data).config
    return configs


def check_study(study: EnergyResolutionStudy, magnitude: float, loops: bool = False) -> None:
    """Resolve every configuration the study will run (the noise table's, and the
    closed loops' at each of their magnitudes), so that a bad key or value is refused
    before any calibration."""
    variant_configs(study, magnitude)
    if not loops:
        return
    if not study.loops:
        raise ConfigError("loops", "is missing from the study: --loops needs it")
    for mag in study.loops["magnitudes"]:
        variant_configs(study, float(mag))


def modal_noise_nm2(config: SimulationConfig, cache_dir: Path | None = None) -> dict[str, float]:
    """Photon-noise variance of the modal estimate (nm^2, summed over modes) at the
    configuration's flux, through its own control matrix; and its detected photons."""
    components = build(config, cache_dir=cache_dir)
    sensor = components.sensor
    variance = sensor.slope_noise_variance()
    matrix = components.control.matrix
    per_mode = (matrix.astype(float) ** 2) @ variance
    return {
        "noise_nm2": float(per_mode.sum()),
        "noise_low_order_nm2": float(per_mode[:50].sum()),
        "detected_photons": float(sensor.reference_frames.sum()),
    }


def noise_table(
    study: EnergyResolutionStudy,
    magnitude: float,
    cache_dir: Path | None = None,
    report: Report | None = None,
) -> list[dict[str, Any]]:
    """One row per variant: noise variance and noise-equivalent magnitudes over the CCD."""
    report = report or (lambda line: None)
    configs = variant_configs(study, magnitude)
    calibrate_together(list(configs.values()), cache_dir, report)
    rows = []
    for label, config in configs.items():
        row = {"variant": label, **_describe(config), **modal_noise_nm2(config, cache_dir)}
        rows.append(row)
        report(f"  {label}: noise {row['noise_nm2']:.4g} nm^2")
    ref = rows[0]
    for row in rows:
        row["magnitudes_gained"] = 2.5 * math.log10(ref["noise_nm2"] / row["noise_nm2"])
        row["magnitudes_gained_low_order"] = 2.5 * math.log10(
            ref["noise_low_order_nm2"] / row["noise_low_order_nm2"]
        )
    return rows


def _describe(config: SimulationConfig) -> dict[str, Any]:
    det = config.detector
    return {
        "detector": det.type,
        "bins": len(config.wfs.wavelengths_nm),
        "resolving_power": float(getattr(det, "resolving_power", math.inf)),
        "scheme": config.control.scheme,
    }


def gain_matrix(
    rows: Sequence[Mapping[str, Any]], layouts: Sequence[str], scheme: str
) -> dict[str, dict[float, float]]:
    """layout -> {R: magnitudes gained} for one scheme (the table of the closing note)."""
    out: dict[str, dict[float, float]] = {}
    for layout in layouts:
        prefix = f"{layout}_"
        out[layout] = {
            row["resolving_power"]: row["magnitudes_gained"]
            for row in rows
            if row["variant"].startswith(prefix) and row["variant"].endswith(f"_{scheme}")
        }
    return out


def format_gain_table(rows: Sequence[Mapping[str, Any]], study: EnergyResolutionStudy) -> list[str]:
    """Markdown: magnitudes gained over the CCD, rows = binning x scheme, columns = R."""
    powers = study.resolving_powers
    head = "| bins | scheme | " + " | ".join(_r_label(r)[1:] for r in powers) + " |"
    lines = [
        "Noise-equivalent magnitudes gained over the broadband CCD (columns: R):",
        "",
        head.replace("| inf", "| inf"),
        "|" + "---|" * (2 + len(powers)),
    ]
    for scheme in study.schemes:
        for layout, gains in gain_matrix(rows, list(study.layouts), scheme).items():
            cells = " | ".join(f"{gains.get(r, float('nan')):+.3f}" for r in powers)
            lines.append(f"| {layout} | {scheme} | {cells} |")
    for label in study.extra:
        row = next(r for r in rows if r["variant"] == label)
        r = _r_label(row["resolving_power"])[1:]
        lines.append(f"| {label} | {row['scheme']} | {row['magnitudes_gained']:+.3f} (R = {r}) |")
    return lines


def write_noise_table(
    rows: Sequence[Mapping[str, Any]],
    study: EnergyResolutionStudy,
    out_dir: Path,
    magnitude: float,
    write_json: Callable[[Path, dict], None] | None = None,
) -> list[Path]:
    """``noise_gain.csv``, ``noise_gain.json``, ``noise_gain.md``, ``noise_gain.png``.

    Each file is written atomically and stamped with the checksum of the rows and the
    magnitude it was made from (the CSV in a comment line and a ``magnitude`` column,
    the JSON as ``rows_stamp``, the Markdown in its last line), so files left by two
    different runs in one folder (a run stopped between two of them) tell themselves
    apart. ``write_json(path, data)`` writes the JSON (the command passes the sealing
    writer of :mod:`soapy_pwfs.experiments.records`, so the table carries an integrity
    record); default: plain JSON, atomically."""
    import hashlib

    from soapy_pwfs.runtime.cache import atomic_write_text

    out_dir.mkdir(parents=True, exist_ok=True)
    # an identifier of what the files were made from (the JSON's integrity record is
    # the writer's); analysis/ does not reach up into experiments/ for it
    made_from = {"magnitude": magnitude, "rows": list(rows)}
    canonical = json.dumps(made_from, sort_keys=True, default=str)
    stamp = hashlib.sha256(canonical.encode()).hexdigest()[:16]
    keys = list(rows[0])
    csv = out_dir / "noise_gain.csv"
    atomic_write_text(
        csv,
        f"# rows {stamp}, magnitude {magnitude:g}\n"
        + ",".join(["magnitude", *keys])
        + "\n"
        + "".join(",".join([f"{magnitude:g}", *(str(r[k]) for k in keys)]) + "\n" for r in rows),
    )
    js = out_dir / "noise_gain.json"
    data = {"magnitude": magnitude, "rows_stamp": stamp, "rows": list(rows)}
    if write_json is None:
        atomic_write_text(js, json.dumps(data, indent=1))
    else:
        write_json(js, data)
    md = out_dir / "noise_gain.md"
    lines = [*format_gain_table(rows, study), "", f"rows {stamp}, magnitude {magnitude:g}"]
    atomic_write_text(md, "\n".join(lines) + "\n")
    return [csv, js, md, _gain_figure(rows, study, out_dir / "noise_gain.png")]


def _gain_figure(rows, study: EnergyResolutionStudy, path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    finite = [r for r in study.resolving_powers if math.isfinite(r)]
    top = 2 * max(finite) if finite else 100.0
    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    for scheme, style in zip(study.schemes, ("-o", "--s", ":^"), strict=False):
        for layout, gains in gain_matrix(rows, list(study.layouts), scheme).items():
            rs = sorted(gains)
            xs = [top if math.isinf(r) else r for r in rs]
            ax.plot(xs, [gains[r] for r in rs], style, label=f"{layout}, {scheme}")
    ax.axhline(0.0, color="k", lw=0.8)
    ax.set_xscale("log")
    ax.set_xlabel("MKID resolving power R at 1000 nm (rightmost: R = infinity)")
    ax.set_ylabel("magnitudes gained over the broadband CCD")
    ax.set_title("Noise-equivalent gain, 450-1800 nm, photon noise only")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def strehl_curves(rows: Sequence[Mapping[str, Any]]) -> dict[str, dict[float, float]]:
    """variant -> {magnitude: Strehl at the science wavelength, mean over seeds}."""
    sums: dict[str, dict[float, list[float]]] = {}
    for row in rows:
        mag = float(row["photometry.magnitude"])
        strehl = float(row["long_exposure_strehl"])
        sums.setdefault(row["variant"], {}).setdefault(mag, []).append(strehl)
    return {v: {m: float(np.mean(s)) for m, s in sorted(c.items())} for v, c in sums.items()}


def magnitude_at_strehl(curve: Mapping[float, float], strehl: float) -> float:
    """Magnitude at which a Strehl-vs-magnitude curve crosses ``strehl`` (linear between
    measured magnitudes; NaN outside them)."""
    mags = sorted(curve)
    for lo, hi in itertools.pairwise(mags):
        s_lo, s_hi = curve[lo], curve[hi]
        if (s_lo - strehl) * (s_hi - strehl) <= 0 and s_lo != s_hi:
            return lo + (hi - lo) * (s_lo - strehl) / (s_lo - s_hi)
    return float("nan")


def loop_gain_lines(rows: Sequence[Mapping[str, Any]]) -> list[str]:
    """Markdown: closed-loop Strehl per variant and magnitude, and magnitudes gained at
    the CCD's Strehl of each magnitude."""
    curves = strehl_curves(rows)
    if REFERENCE not in curves:
        return ["(no closed loop of the reference CCD)"]
    mags = sorted(curves[REFERENCE])
    lines = [
        "| variant | "
        + " | ".join(f"S @ {m:g}" for m in mags)
        + " | "
        + " | ".join(f"mag gained @ S_ccd({m:g})" for m in mags)
        + " |",
        "|" + "---|" * (1 + 2 * len(mags)),
    ]
    for variant, curve in curves.items():
        strehls = " | ".join(f"{curve.get(m, float('nan')):.4f}" for m in mags)
        gains = " | ".join(
            f"{magnitude_at_strehl(curve, curves[REFERENCE][m]) - m:+.2f}" for m in mags
        )
        lines.append(f"| {variant} | {strehls} | {gains} |")
    return lines


def loop_figure(rows: Sequence[Mapping[str, Any]], path: Path) -> Path:
    """Closed-loop Strehl against magnitude, one curve per variant."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    for variant, curve in strehl_curves(rows).items():
        mags = sorted(curve)
        style = "k-o" if variant == REFERENCE else "-o"
        ax.plot(mags, [curve[m] for m in mags], style, label=variant, ms=4)
    ax.set_xlabel("guide-star magnitude (zero-colour star)")
    ax.set_ylabel("long-exposure Strehl at the science wavelength")
    ax.set_title("450-1800 nm pyramid: broadband CCD against MKID energy bins")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path
