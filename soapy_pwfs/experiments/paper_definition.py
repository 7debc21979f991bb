"""The paper's figure definitions (``conf/paper/*.yaml``): reading one profile of one.

A definition names a base configuration, overrides common to every run, its
``kind``, curves (*variants*) and *profiles* (``quick``, ``full``: x values, seeds,
frames, overrides, curves); :func:`load_paper_figure` resolves one profile into a
:class:`PaperFigure`, refusing a bad key by file and key before anything runs.
:func:`sweep_variants` turns a sweep figure's curves and x values into the variants
of one sweep. What each kind computes is :mod:`~soapy_pwfs.experiments.paper`'s.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from soapy_pwfs.assembly import plan_from_dict
from soapy_pwfs.config.loader import (
    apply_override,
    file_name_problem,
    read_config_mapping,
)
from soapy_pwfs.errors import ConfigError

__all__ = ["KINDS", "PLOT_AXES", "PaperFigure", "load_paper_figure", "sweep_variants"]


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


def base_dict(fig: PaperFigure) -> dict:
    data = read_config_mapping(fig.config_path)
    for key, value in fig.overrides.items():
        apply_override(data, key, value)
    return data


def config_for(fig: PaperFigure, extra: Mapping[str, Any] | None = None):
    data = base_dict(fig)
    for key, value in (extra or {}).items():
        apply_override(data, key, value)
    if fig.frames is not None:
        apply_override(data, "loop.frames", int(fig.frames))
    return plan_from_dict(data).config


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
