"""What an MKID buys a pyramid against the detectors instruments use (issue 29): the
noise-equivalent trade table.

A study (``conf/trade/detectors_8m.yaml``) names a base configuration, star colours,
magnitudes, instrument *layouts* (the detector and the light it sees: one MKID over the
whole band, an EMCCD behind a dichroic, an e-APD, the ideal MKID of the paper's results)
and *joint* layouts (two pyramids behind a dichroic, reconstructed together). A layout
that names ``detector.preset: MKID`` is repeated for each of the study's MKID presets.

For every layout, star and magnitude the figure of merit is the **modal noise** of the
layout's own noise-weighted reconstructor at the flat-wavefront operating point: the
detector's noise model (photon noise with its QE and yield, excess noise, read noise,
background, the MKID's dead time and readout limit) propagated through the slopes and
the control matrix, summed over the corrected modes (nm^2). A joint layout stacks its
members' interaction matrices and slope noises into one weighted least-squares
reconstructor. The table then reads, for each layout, the magnitude at which its
noise equals the reference layout's noise at a reference magnitude: with read noise or
background the shift depends on how faint, so it is given at several. Optical gains,
aliasing and the loop's temporal filtering are left out: the closed loops check it.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from soapy_pwfs.config.loader import apply_override, read_config_mapping
from soapy_pwfs.config.schema import SimulationConfig
from soapy_pwfs.config.strict_yaml import short_repr
from soapy_pwfs.errors import ConfigError
from soapy_pwfs.experiments.sweep_point import fingerprint
from soapy_pwfs.families.schemes import control_pair

Report = Callable[[str], None]

#: Placeholder of a layout's preset that each of the study's MKID presets replaces.
MKID_PLACEHOLDER = "MKID"

_KEYS = {
    "base",
    "set",
    "stars",
    "magnitudes",
    "mkid_presets",
    "layouts",
    "joint",
    "reference",
    "reference_magnitudes",
    "compare_with",
    "loops",
}


@dataclass(frozen=True)
class TradeStudy:
    """A trade study definition (see ``conf/trade/detectors_8m.yaml``).

    Attributes
    ----------
    base : pathlib.Path
        The configuration every variant starts from.
    overrides : dict
        Dotted key -> value applied to the base first.
    stars : dict
        Star name -> photometry overrides (its spectrum).
    magnitudes : list of float
        Guide-star magnitudes of the noise table (in ``photometry.reference_band``).
    mkid_presets : list of str
        Presets that replace ``detector.preset: MKID`` in a layout.
    layouts : dict
        Layout name -> {"detector": mapping replacing the base's section, "set":
        dotted overrides}.
    joint : dict
        Joint layout name -> the layouts it reconstructs together.
    reference : str
        The layout every shift is counted from.
    reference_magnitudes : list of float
        Magnitudes of the reference at which the equal-noise shifts are read.
    loops : dict
        The closed loops (``soapy_pwfs.experiments.trade_loops``); empty: none.
    compare_with : list of str
        Further layouts or joint layouts every shift is also counted from (the
        detectors an instrument would otherwise use).
    """

    base: Path
    overrides: dict[str, Any]
    stars: dict[str, dict[str, Any]]
    magnitudes: list[float]
    mkid_presets: list[str]
    layouts: dict[str, dict[str, Any]]
    joint: dict[str, list[str]]
    reference: str
    reference_magnitudes: list[float]
    loops: dict[str, Any] = field(default_factory=dict)
    compare_with: list[str] = field(default_factory=list)


def load_trade_study(path: str | Path) -> TradeStudy:
    """Read and check a study YAML (strict reader: a key given twice is refused)."""
    path = Path(path)
    data = read_config_mapping(path)  # bounded, strict: a key given twice is refused
    unknown = sorted(set(data) - _KEYS)
    if unknown:
        raise ConfigError(
            short_repr(unknown[0]), f"is not a study key; the keys are {sorted(_KEYS)}"
        )
    for key in ("base", "stars", "magnitudes", "layouts", "reference", "reference_magnitudes"):
        if key not in data:
            raise ConfigError(key, f"is missing from the study {path}")
    layouts = {}
    for name, spec_ in (data["layouts"] or {}).items():
        spec_ = dict(spec_ or {})
        extra = set(spec_) - {"detector", "set"}
        if extra:
            raise ConfigError(f"layouts.{name}", f"takes detector: and set: only (got {extra})")
        layouts[str(name)] = {
            "detector": dict(spec_.get("detector") or {}),
            "set": dict(spec_.get("set") or {}),
        }
    joint = {str(k): [str(m) for m in v] for k, v in (data.get("joint") or {}).items()}
    for name, members in joint.items():
        missing = [m for m in members if m not in layouts]
        if len(members) < 2 or missing:
            raise ConfigError(
                f"joint.{name}", f"needs two or more layouts of the study (unknown: {missing})"
            )
    if data["reference"] not in layouts:
        raise ConfigError("reference", f"must be one of the layouts {list(layouts)}")
    study = TradeStudy(
        base=(path.parent / str(data["base"])).resolve(),
        overrides=dict(data.get("set") or {}),
        stars={str(k): dict(v or {}) for k, v in data["stars"].items()},
        magnitudes=[float(m) for m in data["magnitudes"]],
        mkid_presets=[str(p) for p in data.get("mkid_presets") or []],
        layouts=layouts,
        joint=joint,
        reference=str(data["reference"]),
        reference_magnitudes=[float(m) for m in data["reference_magnitudes"]],
        loops=dict(data.get("loops") or {}),
        compare_with=[str(c) for c in data.get("compare_with") or []],
    )
    labels = [*layout_variants(study), *joint_variants(study)]
    unknown = [c for c in study.compare_with if c not in labels]
    if unknown:
        raise ConfigError("compare_with", f"names layouts of the study {labels} (got {unknown})")
    if any(_uses_placeholder(v) for v in layouts.values()) and not study.mkid_presets:
        raise ConfigError("mkid_presets", "a layout names preset MKID: list the presets")
    return study


def _uses_placeholder(layout: Mapping[str, Any]) -> bool:
    return layout["detector"].get("preset") == MKID_PLACEHOLDER


def layout_variants(study: TradeStudy) -> dict[str, dict[str, Any]]:
    """Variant label -> layout spec, the MKID placeholder expanded (``mkid@mkid_today``)."""
    out: dict[str, dict[str, Any]] = {}
    for name, layout in study.layouts.items():
        if not _uses_placeholder(layout):
            out[name] = layout
            continue
        for preset in study.mkid_presets:
            out[f"{name}@{preset}"] = {
                "detector": {**layout["detector"], "preset": preset},
                "set": layout["set"],
            }
    return out


def joint_variants(study: TradeStudy) -> dict[str, list[str]]:
    """Joint label -> its member variant labels (an MKID member expanded per preset)."""
    variants = layout_variants(study)
    out = {}
    for name, members in study.joint.items():
        expanded = [[v for v in variants if v == m or v.startswith(f"{m}@")] for m in members]
        for combo in _product(expanded):
            suffix = "".join(f"@{c.split('@', 1)[1]}" for c in combo if "@" in c)
            out[f"{name}{suffix}"] = list(combo)
    return out


def _product(lists: Sequence[Sequence[str]]) -> list[tuple[str, ...]]:
    out: list[tuple[str, ...]] = [()]
    for options in lists:
        out = [(*prefix, o) for prefix in out for o in options]
    return out


def variant_config(
    study: TradeStudy, variant: str, star: str, magnitude: float
) -> SimulationConfig:
    """The resolved configuration of one layout variant, star and magnitude."""
    from soapy_pwfs.assembly.plan import plan_from_dict

    layout = layout_variants(study)[variant]
    data = read_config_mapping(study.base)
    for key, value in study.overrides.items():
        apply_override(data, key, value)
    for key, value in study.stars[star].items():
        apply_override(data, key, value)
    if layout["detector"]:
        data["detector"] = dict(layout["detector"])
    for key, value in layout["set"].items():
        apply_override(data, key, value)
    apply_override(data, "photometry.magnitude", magnitude)
    data["name"] = f"trade_{variant.replace('@', '_')}_{star}_m{magnitude:g}"
    plan = plan_from_dict(data)
    if plan.warnings:
        raise ConfigError(
            f"layouts.{variant.split('@')[0]}",
            f"({star}, magnitude {magnitude:g}) is a configuration the package warns about: "
            + plan.warnings[0],
        )
    return plan.config


def check_trade_study(study: TradeStudy) -> int:
    """Resolve every configuration of the study before any calibration; their count."""
    count = 0
    for variant in layout_variants(study):
        for star in study.stars:
            for magnitude in study.magnitudes:
                variant_config(study, variant, star, magnitude)
                count += 1
    return count


def noise_operating_point(
    config: SimulationConfig, cache_dir: Path | None = None
) -> dict[str, Any]:
    """Modal noise of a configuration at its flux through its own control matrix, and
    what a joint reconstruction needs (interaction matrix, slope noise)."""
    from soapy_pwfs.assembly.build import build

    components = build(config, cache_dir=cache_dir)
    sensor = components.sensor
    variance = sensor.slope_noise_variance()
    matrix = components.control.matrix.astype(float)
    return {
        "noise_nm2": float(sensor.modal_noise_variance(matrix).sum()),
        "detected_counts": float(sensor.reference_frames.sum()),
        "interaction": np.asarray(components.interaction, dtype=float),
        "slope_variance": np.asarray(variance, dtype=float),
        "rcond": config.control.svd_rcond,
        "sensor": sensor,
    }


def joint_noise_nm2(points: Sequence[Mapping[str, Any]]) -> float:
    """Modal noise of one noise-weighted least-squares reconstructor over several
    sensors (their interaction matrices stacked, their slope noises independent)."""
    from soapy_pwfs.control.reconstructor import svd_control_matrix

    interaction = np.vstack([p["interaction"] for p in points])
    variance = np.concatenate([p["slope_variance"] for p in points])
    control = svd_control_matrix(interaction, 0, points[0]["rcond"], 1.0 / np.sqrt(variance))
    matrix = control.matrix.astype(float)
    noise, start = 0.0, 0
    for p in points:  # independent detectors: each one's pixels through its block
        stop = start + p["interaction"].shape[0]
        noise += float(p["sensor"].modal_noise_variance(matrix[:, start:stop]).sum())
        start = stop
    return noise


def row_name(variant: str, star: str, magnitude: float) -> str:
    """File name of one finished row (``rows/NAME.json``)."""
    return f"{variant.replace('@', '__').replace('+', '_and_')}__{star}__m{magnitude:g}.json"


def finished_rows(
    study: TradeStudy,
    rows_dir: Path,
    read_json: Callable[[Path], dict | None] | None = None,
) -> list[dict[str, Any]]:
    """The rows of the study already in ``rows_dir`` (nothing computed), in study order."""
    read_json = read_json or (lambda p: json.loads(p.read_text()) if p.exists() else None)
    labels = [*layout_variants(study), *joint_variants(study)]
    rows = []
    for star in study.stars:
        for magnitude in study.magnitudes:
            for label in labels:
                row = read_json(rows_dir / row_name(label, star, magnitude))
                if row is not None:
                    rows.append(row)
    return rows


def compute_rows(
    study: TradeStudy,
    rows_dir: Path,
    cache_dir: Path | None = None,
    report: Report | None = None,
    write_json: Callable[[Path, dict], None] | None = None,
    read_json: Callable[[Path], dict | None] | None = None,
) -> list[dict[str, Any]]:
    """Every (layout variant, star, magnitude) row and every joint row; each finished
    row is written to ``rows_dir`` at once and read back, not recomputed, when the
    command is run again (a stopped study resumes). Stars in turn, each magnitude
    with every layout, so a stopped study has whole stars first."""
    report = report or (lambda line: None)
    write_json = write_json or (lambda p, d: p.write_text(json.dumps(d)))
    read_json = read_json or (lambda p: json.loads(p.read_text()) if p.exists() else None)
    rows_dir.mkdir(parents=True, exist_ok=True)
    rows: list[dict[str, Any]] = []
    joints = joint_variants(study)
    for star in study.stars:
        for magnitude in study.magnitudes:
            configs = {v: variant_config(study, v, star, magnitude) for v in layout_variants(study)}
            prints = {v: fingerprint(c) for v, c in configs.items()}

            def current(path: Path, key: str, stamp: Any) -> dict[str, Any] | None:
                row = read_json(path)
                if row is not None and row.get(key) != stamp:
                    report(f"  {path.name}: made from another configuration, computed again")
                    return None
                if row is not None and row.get("noise_model") != NOISE_MODEL:
                    report(f"  {path.name}: made by an earlier noise model, computed again")
                    return None
                return row

            joint_rows = {
                j: current(
                    rows_dir / row_name(j, star, magnitude),
                    "member_fingerprints",
                    [prints[m] for m in members],
                )
                for j, members in joints.items()
            }
            needed = {m for j, members in joints.items() if joint_rows[j] is None for m in members}
            points: dict[str, dict[str, Any]] = {}
            for variant, config in configs.items():
                path = rows_dir / row_name(variant, star, magnitude)
                row = current(path, "fingerprint", prints[variant])
                if row is None or variant in needed:
                    report(f"  {variant}, {star}, magnitude {magnitude:g}")
                    points[variant] = point = noise_operating_point(config, cache_dir)
                    if row is None:
                        row = _row(variant, star, magnitude, config, point["noise_nm2"], point)
                        write_json(path, row)
                rows.append(row)
            for joint, members in joints.items():
                row = joint_rows[joint]
                if row is None:
                    row = {
                        "variant": joint,
                        "star": star,
                        "magnitude": magnitude,
                        "members": members,
                        "noise_nm2": joint_noise_nm2([points[m] for m in members]),
                        "detected_counts": sum(points[m]["detected_counts"] for m in members),
                        "member_fingerprints": [prints[m] for m in members],
                        "noise_model": NOISE_MODEL,
                    }
                    write_json(rows_dir / row_name(joint, star, magnitude), row)
                rows.append(row)
    return rows


def _row(variant, star, magnitude, config: SimulationConfig, noise, point) -> dict[str, Any]:
    det = config.detector
    return {
        "variant": variant,
        "star": star,
        "magnitude": magnitude,
        "detector": det.type,
        "preset": det.preset,
        "wavelengths_nm": list(config.wfs.wavelengths_nm),
        "scheme": "/".join(control_pair(config.control)),
        "noise_nm2": noise,
        "detected_counts": point["detected_counts"],
        "fingerprint": fingerprint(config),
        "noise_model": NOISE_MODEL,
    }


#: How the rows' modal noise is computed; a row made otherwise is computed again.
#: "pixel_covariance": every pixel's count variance through the control matrix with
#: its Sx / Sy signs, a dead-time MKID's counts sub-Poisson and its bins anticorrelated
#: (earlier rows: per-slope variances, dead-time counts Poisson).
NOISE_MODEL = "pixel_covariance"


def read_sealed_row(path: Path) -> dict[str, Any] | None:
    """A finished row, or None when it is missing or its integrity record fails (then
    it is computed again)."""
    from soapy_pwfs.experiments.records import RECORD_KEY, row_problem

    if not path.exists():
        return None
    try:
        row = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    if not isinstance(row, dict) or row_problem(row) is not None:
        return None
    row.pop(RECORD_KEY, None)
    return row
