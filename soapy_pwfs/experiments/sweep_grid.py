"""A sweep's grid: its points, and the checks that every result row says what ran.

:func:`expand_grid` makes the points (:class:`SweepPoint`): the product of the grid
axes, the variants and the seeds.

A row is labelled with its grid values; a label that is not what the run used makes a
table that lies. Refused before any point runs, each with a one-line
:class:`~soapy_pwfs.errors.ConfigError` naming the option and the fix:

- ``seed`` as a grid axis or in a variant: every point already runs ``--seeds``
  atmospheres and sets the seed itself (the axis value would be overwritten);
- ``loop.frames`` as an axis or in a variant together with ``--frames``, which would
  replace every axis value;
- a value listed twice on one axis (two labels for one configuration: the mean over
  "seeds" would count one run twice), and repeated explicit seeds;
- more than :data:`MAX_POINTS` points (``--max-points`` raises the cap); from
  :data:`REPORT_POINTS` points on, the size is reported before the configurations
  are validated;
- as a backstop, any grid or variant value that the resolved configuration of its
  point does not hold (:func:`override_mismatch`).
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from soapy_pwfs.config.loader import coerce_integer
from soapy_pwfs.config.strict_yaml import short_repr
from soapy_pwfs.errors import ConfigError

#: Most points a sweep may have unless ``max_points`` says otherwise.
MAX_POINTS = 100_000
#: From this many points on, a sweep reports its size before validating them.
REPORT_POINTS = 10_000

_SEED_FIX = (
    "every point runs --seeds N atmospheres, seeds S..S+N-1 from the configuration's "
    "seed S: use --seeds N and --set seed=S"
)


def grid_size(
    grid: Mapping[str, Sequence[Any]], variants: Mapping[str, Any] | None, n_seeds: int
) -> int:
    """Number of points of a grid (axes x variants x seeds), without expanding it."""
    n = max(1, len(variants or {})) * n_seeds
    for values in grid.values():
        n *= len(values)
    return n


def _identity(value: Any) -> str:
    """One text per configuration value: 8 and 8.0 are one grid value."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return json.dumps(value, sort_keys=True, default=str)
    return repr(float(value))


def check_grid(
    grid: Mapping[str, Sequence[Any]],
    variants: Mapping[str, Mapping[str, Any]] | None,
    frames: int | None,
    n_seeds: int,
    max_points: int = MAX_POINTS,
) -> int:
    """Refuse a grid whose rows would not say what ran; returns its number of points.

    Raises
    ------
    ConfigError
        Naming ``--param`` / ``--variant`` / ``--frames`` / ``--max-points`` and the fix.
    """
    if isinstance(max_points, bool) or not isinstance(max_points, int) or max_points < 1:
        raise ConfigError("--max-points", f"must be an integer >= 1 (got {max_points!r})")
    for key, values in grid.items():
        if key == "seed":
            raise ConfigError("--param", f"'seed' cannot be a grid axis: {_SEED_FIX}")
        if key == "loop.frames" and frames is not None:
            raise ConfigError(
                "--param",
                f"'loop.frames' is a grid axis and --frames {frames} is given, which would "
                "replace every value of the axis: drop --frames or the axis",
            )
        seen: dict[str, Any] = {}
        for value in values:
            ident = _identity(value)
            if ident in seen:
                raise ConfigError(
                    "--param",
                    f"'{key}' lists {short_repr(value)} twice (as {short_repr(seen[ident])} "
                    "too): each value is one point; repeat atmospheres with --seeds",
                )
            seen[ident] = value
    for name, body in (variants or {}).items():
        if "seed" in body:
            raise ConfigError("--variant", f"'{name}' sets seed: {_SEED_FIX}")
        if "loop.frames" in body and frames is not None:
            raise ConfigError(
                "--variant",
                f"'{name}' sets loop.frames and --frames {frames} is given, which would "
                "replace it: drop one of them",
            )
    n = grid_size(grid, variants, n_seeds)
    if n > max_points:
        axes = " x ".join(f"{len(v)} {k}" for k, v in grid.items()) or "no axis"
        raise ConfigError(
            "--param",
            f"the grid has {n} points ({axes}, {max(1, len(variants or {}))} variant(s), "
            f"{n_seeds} seed(s)), more than {max_points}: split it into sweeps sharing a "
            "--store, or raise the cap with --max-points",
        )
    return n


def check_seed_list(seeds: Sequence[Any]) -> list[int]:
    """Explicit seeds as integers, each once."""
    out = [coerce_integer("--seeds", s) for s in seeds]
    if not out:
        raise ConfigError("--seeds", "needs at least one seed")
    repeated = sorted({s for s in out if out.count(s) > 1})
    if repeated:
        raise ConfigError(
            "--seeds", f"seed(s) {repeated} given twice: the same atmosphere would count twice"
        )
    if min(out) < 0:
        raise ConfigError("--seeds", f"seeds must be >= 0 (got {min(out)})")
    return out


def _same(wanted: Any, actual: Any) -> bool:
    if isinstance(actual, list):
        items = list(wanted) if isinstance(wanted, (list, tuple)) else [wanted]
        if len(items) == 1 and len(actual) > 1:  # one value for every band
            items = items * len(actual)
        return len(items) == len(actual) and all(
            _same(w, a) for w, a in zip(items, actual, strict=True)
        )
    if isinstance(actual, dict):
        return isinstance(wanted, Mapping) and all(
            k in actual and _same(v, actual[k]) for k, v in wanted.items()
        )
    if isinstance(actual, bool) or isinstance(wanted, bool):
        return wanted == actual
    if isinstance(actual, (int, float)):
        try:
            w = float(wanted)
        except (TypeError, ValueError):
            return False
        return w == float(actual) or (math.isnan(w) and math.isnan(float(actual)))
    return wanted == actual


def override_mismatch(resolved: Mapping[str, Any], overrides: Sequence[tuple[str, Any]]):
    """The first ``(key, wanted, actual)`` whose value the resolved configuration lost.

    ``resolved`` is :func:`~soapy_pwfs.config.loader.config_to_dict` of the point's
    configuration; ``overrides`` its grid and variant values. None when all hold.
    """
    for key, wanted in overrides:
        node: Any = resolved
        for part in key.split("."):
            if not isinstance(node, Mapping) or part not in node:
                node = _MISSING
                break
            node = node[part]
        if node is not _MISSING and not _same(wanted, node):
            return key, wanted, node
    return None


_MISSING = object()


@dataclass(frozen=True)
class SweepPoint:
    """One closed-loop run of a sweep."""

    overrides: tuple[tuple[str, Any], ...]
    labels: tuple[tuple[str, Any], ...]
    seed: int

    @property
    def point_id(self) -> str:
        """Stable identifier (hash of the overrides and seed)."""
        text = json.dumps([list(self.overrides), self.seed], sort_keys=True, default=str)
        return hashlib.sha256(text.encode()).hexdigest()[:12]


def expand_grid(
    grid: Mapping[str, Sequence[Any]],
    variants: Mapping[str, Mapping[str, Any]] | None,
    seeds: Sequence[int],
) -> list[SweepPoint]:
    """Cartesian product of the grid axes, the variants and the seeds."""
    axes = list(grid.items())
    variant_items = list((variants or {}).items()) or [(None, {})]
    points = []
    for values in itertools.product(*[v for _, v in axes]):
        for name, extra in variant_items:
            overrides = dict(zip([k for k, _ in axes], values, strict=True))
            overrides.update(extra)
            labels = dict(zip([k for k, _ in axes], values, strict=True))
            if name is not None:
                labels = {"variant": name, **labels}
            for seed in seeds:
                points.append(
                    SweepPoint(tuple(sorted(overrides.items())), tuple(labels.items()), int(seed))
                )
    return points
