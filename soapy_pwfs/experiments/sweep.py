"""Parameter sweeps with resumable results, serial, on local processes or on Dask.

A sweep is a base configuration, a grid (dotted key -> values, plus optional named
*variants*, each a set of overrides applied together) and a number of atmospheres
(seeds). Every grid point is written to ``points/<id>.json`` as soon as it finishes
(atomic rename), with a *fingerprint*: the hash of its fully resolved configuration
(base file, ``--set`` overrides, grid values, frames, seed) and the package version.
A resumed sweep reuses a stored point only when its fingerprint matches and says which
points it recomputes and why. A point stopped by Ctrl-C or SIGTERM is never written.
``results.csv`` holds one row per finished point and ``results_mean.csv`` the mean and
standard deviation over seeds; both are rewritten after every point, so an interrupted
sweep loses at most the points that were running. Pool workers of the ``processes``
scheduler end when the sweep that started them dies, even by SIGKILL.

This module checks a sweep's inputs, locks its folder and drives it; the parts are
modules of their own: the grid and its points (:mod:`.sweep_grid`), one point's run
and fingerprint (:mod:`.sweep_point`), the result tables (:mod:`.sweep_tables`), the
resume (:mod:`.sweep_resume`), the shared store (:mod:`.sweep_store`, with
:mod:`.store_claims`) and the schedulers (:mod:`.sweep_schedulers`).
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from soapy_pwfs._version import __version__
from soapy_pwfs.assembly.shared_calibration import calibrate_together
from soapy_pwfs.config.loader import (
    apply_override,
    coerce_integer,
    config_from_dict,
    config_to_dict,
    read_config_mapping,
)
from soapy_pwfs.config.strict_yaml import short_repr
from soapy_pwfs.errors import ConfigError
from soapy_pwfs.experiments.store_claims import try_claim
from soapy_pwfs.experiments.sweep_grid import (
    MAX_POINTS,
    REPORT_POINTS,
    SweepPoint,
    check_grid,
    check_seed_list,
    expand_grid,
    override_mismatch,
)
from soapy_pwfs.experiments.sweep_point import fingerprint, point_config, write_point
from soapy_pwfs.experiments.sweep_resume import finished_points, reusable_points
from soapy_pwfs.experiments.sweep_schedulers import (
    check_sweep_scheduler,
    run_dask,
    run_processes,
    run_serial,
)
from soapy_pwfs.experiments.sweep_store import reuse_from_store, store_point, stored_run
from soapy_pwfs.experiments.sweep_tables import point_labels, relabel, write_tables
from soapy_pwfs.interfaces.preflight import check_config_outputs, check_output_dir, check_resources
from soapy_pwfs.runtime.cache import (
    LockHeldError,
    atomic_write_text,
    exclusive_lock,
    remove_stale_temporaries,
)

Report = Callable[[str], None]


def run_sweep(
    config_path: str | Path,
    grid: Mapping[str, Sequence[Any]],
    seeds: int | Sequence[int] = 4,
    out_dir: str | Path = "runs/sweep",
    frames: int | None = None,
    variants: Mapping[str, Mapping[str, Any]] | None = None,
    scheduler: str = "serial",
    progress: Report | None = None,
    overrides: Mapping[str, Any] | None = None,
    store: str | Path | None = None,
    max_points: int | None = None,
) -> list[dict]:
    """Run (or resume) a sweep and return its result rows.

    Parameters
    ----------
    config_path : path
        Base YAML configuration.
    grid : mapping
        Dotted key -> list of values.
    seeds : int or sequence of int
        Number of atmospheres (seeds ``base, base+1, ...``) or explicit seeds.
    out_dir : path
        Sweep folder; resumed when it exists.
    frames : int, optional
        Frames per run (overrides ``loop.frames``).
    variants : mapping, optional
        Named override sets, e.g. ``{"single-500": {"control.scheme": "single",
        "control.band": 0}}``.
    scheduler : str
        ``serial``; ``processes`` (local pool); ``dask`` (local Dask cluster) or a
        Dask scheduler address such as ``tcp://host:8786``.
    progress : callable, optional
        Receives one line per finished point, and what a resume reuses and recomputes.
    overrides : mapping, optional
        Dotted key -> value applied to the base configuration (``--set``).
    store : path, optional
        A folder of finished runs shared between sweeps, one ``<fingerprint>.json``
        per run: a point whose fully resolved configuration was already run by any
        sweep using the same store is taken from it instead of run again (the paper's
        figures share their single-band and scheme runs this way). Every point this
        sweep finishes is added to it.
    max_points : int, optional
        Most points the grid may have (default :data:`~.sweep_grid.MAX_POINTS`).

    Raises
    ------
    ConfigError
        Before any point runs: bad config, override, grid value, seeds, scheduler or
        sweep folder; a grid whose rows would not say what ran (``seed`` as an axis,
        ``loop.frames`` beside ``frames``, a value twice, see
        :mod:`~soapy_pwfs.experiments.sweep_grid`); a sweep folder another process is
        writing.
    """
    out_dir = Path(out_dir)
    report = progress or (lambda line: None)
    base = read_config_mapping(config_path)
    for key, value in (overrides or {}).items():
        apply_override(base, key, value)
    seed_list = seeds_of(base, seeds)
    _check_sweep_inputs(grid, frames, scheduler)
    cap = MAX_POINTS if max_points is None else max_points
    n_points = check_grid(grid, variants, frames, len(seed_list), cap)
    if n_points >= REPORT_POINTS:
        report(
            f"sweep: {n_points} points; validating each configuration before any runs "
            "(a line per 10 %)"
        )
    points = expand_grid(grid, variants, seed_list)
    configs = _validated_configs(
        base, points, frames, report if n_points >= REPORT_POINTS else None
    )
    _check_sweep_folder(out_dir)
    store = check_output_dir(Path(store), "--store") if store is not None else None
    plan = _SweepPlan(
        config_path, dict(grid), variants, seed_list, points, configs, base, out_dir, frames
    )
    with _sweep_lock(out_dir):
        return _run_checked_sweep(plan, scheduler, report, overrides, store)


def _validated_configs(base, points, frames, report: Report | None) -> dict[str, Any]:
    """Every point's resolved configuration, checked, before any point runs.

    A typo must not surface after hours, nor a row whose labels are not what ran.
    """
    configs = {}
    step = max(1, len(points) // 10)
    for i, point in enumerate(points, 1):
        configs[point.point_id] = config = point_config(base, point, frames)
        check_resources(config)
        check_config_outputs(config)
        lost = override_mismatch(config_to_dict(config), point.overrides)
        if lost is not None:
            key, wanted, actual = lost
            raise ConfigError(
                key,
                f"the sweep sets {short_repr(wanted)} but the run would use "
                f"{short_repr(actual)} (another setting replaces it): its rows would be "
                "labelled with a value that did not run; remove the conflict",
            )
        if report is not None and (i % step == 0 or i == len(points)):
            report(f"sweep: validated {i}/{len(points)} configurations")
    return configs


#: The lock file a running sweep holds in its folder.
SWEEP_LOCK = ".sweep.lock"


#: Files that make a folder a sweep folder (which a sweep may resume and rewrite).
SWEEP_FOLDER_MARKS = ("sweep.yaml", "points")


def _check_sweep_folder(out_dir: Path) -> None:
    """``--out`` must be new, empty or a sweep folder: its tables are rewritten."""
    check_output_dir(out_dir)
    entries = [p for p in out_dir.iterdir() if p.name != SWEEP_LOCK]
    if entries and not any((out_dir / m).exists() for m in SWEEP_FOLDER_MARKS):
        raise ConfigError(
            "--out",
            f"{out_dir} is a non-empty folder that is not a sweep folder (no sweep.yaml or "
            "points/): its results.csv, results_mean.csv and figures would be replaced; "
            "choose a new or empty folder",
        )


@contextlib.contextmanager
def _sweep_lock(out_dir: Path):
    """One sweep at a time per folder: a second is refused, naming the first's pid."""
    try:
        with exclusive_lock(out_dir / SWEEP_LOCK):
            yield
    except LockHeldError as exc:
        raise ConfigError(
            "--out",
            f"{out_dir} is being written by another sweep ({exc.owner}): wait for it, or "
            "share runs between sweeps with their own --out and one --store",
        ) from None


@dataclass(frozen=True)
class _SweepPlan:
    """A sweep's checked inputs: its points and their resolved configurations."""

    config_path: str | Path
    grid: dict[str, Sequence[Any]]
    variants: Mapping[str, Mapping[str, Any]] | None
    seed_list: list[int]
    points: list[SweepPoint]
    configs: dict[str, Any]
    base: dict
    out_dir: Path
    frames: int | None


def _run_checked_sweep(
    plan: _SweepPlan, scheduler: str, report: Report, overrides, store: Path | None
) -> list[dict]:
    """:func:`run_sweep` once its inputs are checked and its folder locked."""
    config_path, grid, variants = plan.config_path, plan.grid, plan.variants
    seed_list, points, configs = plan.seed_list, plan.points, plan.configs
    base, out_dir, frames = plan.base, plan.out_dir, plan.frames
    (out_dir / "points").mkdir(exist_ok=True)
    remove_stale_temporaries(out_dir / "points")
    _write_definition(out_dir, config_path, overrides, grid, variants, seed_list, frames)
    done, stale = reusable_points(points, configs, finished_points(out_dir, report))
    from_store = reuse_from_store(store, points, configs, done, stale, out_dir, report)
    todo = [p for p in points if p.point_id not in done]
    n_stale = sum(len(v) for v in stale.values())
    shared = f", {from_store} of them from the store {store}" if from_store else ""
    report(
        f"sweep: {len(points)} points, {len(done)} already done{shared}, "
        f"{len(todo)} to run ({n_stale} to recompute, {len(todo) - n_stale} new) ({scheduler})"
    )
    for why, ids in stale.items():
        report(f"sweep: recomputing {len(ids)} point(s) whose settings changed: {why}")
    rows = [done[p.point_id] for p in points if p.point_id in done]

    if todo and scheduler in ("serial", "dask"):  # a local Dask cluster shares this cache
        # configurations that differ only in how they read the light (detector, energy
        # resolution, binning, reduction) share one optics pass of calibration. Not
        # before the `processes` pool: it forks this process, and a fork of a process
        # holding FFTW/BLAS threads can inherit a held lock (its points calibrate alone)
        calibrate_together([configs[p.point_id] for p in todo], report=report, min_group=2)
    clock = _Eta(len(todo))

    def finished(row: dict, stored: bool = False) -> None:
        write_point(out_dir, row)  # again: a remote Dask worker may not share this disk
        if store is not None and not stored:
            store_point(store, row)
        rows.append(row)
        write_tables(out_dir, rows)
        report(f"[{len(rows)}/{len(points)}] {point_labels(row)}{clock.tick()}")

    if scheduler == "serial":
        # Another sweep sharing the store may have made a point since this one started,
        # or be making it now (its claim): the point is then deferred, not run twice.
        def made_meanwhile(point: SweepPoint) -> dict | None:
            row = stored_run(store, fingerprint(configs[point.point_id]))
            return None if row is None else relabel(row, point)

        def claim(point: SweepPoint) -> Path | bool:
            if store is None:
                return True
            return try_claim(store, fingerprint(configs[point.point_id])) or False

        run_serial(base, todo, frames, str(out_dir), finished, made_meanwhile, claim, report)
    else:
        runner = run_processes if scheduler == "processes" else run_dask
        runner(scheduler, base, todo, frames, str(out_dir), finished)
    write_tables(out_dir, rows)
    return rows


class _Eta:
    """Time left from the mean time per point run so far (in this call)."""

    def __init__(self, n_todo: int) -> None:
        self.n_todo = n_todo
        self.done = 0
        self.start = time.perf_counter()

    def tick(self) -> str:
        self.done += 1
        left = self.n_todo - self.done
        if left <= 0:
            return ""
        seconds = (time.perf_counter() - self.start) / self.done * left
        hours, minutes = divmod(round(seconds / 60), 60)
        return f" (about {hours}h{minutes:02d} left)" if hours else f" (about {minutes} min left)"


def seeds_of(base: Mapping[str, Any], seeds: int | Sequence[int]) -> list[int]:
    """Seeds ``base, base+1, ...`` for a count, or the explicit list."""
    if isinstance(seeds, int):
        if isinstance(seeds, bool) or seeds < 1:
            raise ConfigError("--seeds", f"must be >= 1 atmospheres (got {seeds})")
        base_seed = coerce_integer("seed", base.get("seed", 1))
        if base_seed < 0:
            config_from_dict(base)  # names the bad 'seed' with the schema's bound
        return list(range(base_seed, base_seed + seeds))
    return check_seed_list(seeds)


def _check_sweep_inputs(
    grid: Mapping[str, Sequence[Any]], frames: int | None, scheduler: str
) -> None:
    if frames is not None and (isinstance(frames, bool) or int(frames) < 1):
        raise ConfigError("--frames", f"must be >= 1 (got {frames})")
    for key, values in grid.items():
        if not key or not list(values):
            raise ConfigError("--param", f"'{key}' needs KEY=V1,V2,... with at least one value")
    check_sweep_scheduler(scheduler)


class _PlainDumper(yaml.SafeDumper):
    """Writes a value shared by several variants in full each time (no ``&id001``
    anchors): the file is for people, and is the same whether values are shared."""

    def ignore_aliases(self, data) -> bool:
        return True


def _write_definition(out_dir, config_path, overrides, grid, variants, seed_list, frames) -> None:
    """``sweep.yaml``: what the folder holds, for people (resume reads the points)."""
    atomic_write_text(
        out_dir / "sweep.yaml",
        yaml.dump(
            {
                "config": str(config_path),
                "set": {k: v for k, v in (overrides or {}).items()},
                "grid": {k: list(v) for k, v in grid.items()},
                "variants": {k: dict(v) for k, v in (variants or {}).items()},
                "seeds": seed_list,
                "frames": frames,
                "version": __version__,
            },
            sort_keys=False,
            Dumper=_PlainDumper,
        ),
    )
