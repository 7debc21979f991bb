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
"""

from __future__ import annotations

import contextlib
import csv
import hashlib
import itertools
import json
import os
import re
import signal
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from soapy_pwfs._version import __version__
from soapy_pwfs.assembly import plan_from_dict
from soapy_pwfs.cache import (
    LockHeldError,
    atomic_write_text,
    atomic_writer,
    exclusive_lock,
    hash_inputs,
    remove_stale_temporaries,
)
from soapy_pwfs.config.loader import (
    apply_override,
    coerce_integer,
    config_from_dict,
    config_to_dict,
    fingerprint_dict,
    read_config_mapping,
)
from soapy_pwfs.config.strict_yaml import short_repr
from soapy_pwfs.errors import ConfigError
from soapy_pwfs.experiments.records import (
    RECORD_KEY,
    UNSEALED,
    UNSEALED_SOURCE_KEY,
    row_problem,
    seal_folder,
    write_row,
)
from soapy_pwfs.experiments.store_claims import CLAIMS_FOLDER, process_alive, release, try_claim
from soapy_pwfs.experiments.sweep_grid import (
    MAX_POINTS,
    REPORT_POINTS,
    check_grid,
    check_seed_list,
    override_mismatch,
)
from soapy_pwfs.loop import Simulation
from soapy_pwfs.preflight import check_config_outputs, check_output_dir, check_resources

Report = Callable[[str], None]

#: Columns of results_mean.csv after the grid labels.
MEAN_COLUMNS = (
    "n_seeds",
    "strehl_mean",
    "strehl_std",
    "residual_rms_nm_mean",
    "photons_per_frame",
    "seconds_per_frame",
)

#: Row keys that are results or bookkeeping, not grid labels.
RESULT_KEYS = frozenset(
    {
        "point_id",
        "seed",
        "long_exposure_strehl",
        "mean_strehl",
        "residual_rms_nm",
        "residual_rms_nm_last10pct",
        "seconds_per_frame",
        "wall_s",
        "frames",
        "fingerprint",
        "version",
        "note",
        "empty_frames",
    }
)
#: Row keys kept out of results.csv (nested values).
NESTED_KEYS = frozenset(
    {
        "overrides",
        "photons_per_frame",
        "config",
        "long_exposure_strehl_halves",
        RECORD_KEY,
        UNSEALED_SOURCE_KEY,
    }
)

_POINT_FILE = re.compile(r"[0-9a-f]{12}\.json")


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


#: Bump when a change of the code alters the result of an unchanged configuration
#: (physics, numerics, random draws): every stored run then reads as stale and is
#: recomputed. A stored run is reused on its configuration's fingerprint alone, across
#: sessions and machines (results/paper/store), so this is what keeps a campaign from
#: mixing results of two models. 0 leaves the fingerprints of the first campaign as
#: they were.
MODEL_REVISION = 0


def fingerprint(config) -> str:
    """Hash of everything that determines a point's result: resolved configuration
    (its canonical form, :func:`~soapy_pwfs.config.loader.fingerprint_dict`), package
    version and :data:`MODEL_REVISION`."""
    payload = {"config": fingerprint_dict(config), "version": __version__}
    if MODEL_REVISION:
        payload["model_revision"] = MODEL_REVISION
    return hash_inputs(payload)


def _flatten(data: Any, prefix: str = "") -> dict[str, Any]:
    if isinstance(data, Mapping):
        out = {}
        for key, value in data.items():
            out.update(_flatten(value, f"{prefix}{key}."))
        return out
    return {prefix.rstrip("."): data}


def _differences(old: Any, new: Mapping[str, Any], limit: int = 3) -> str:
    """Short text of the resolved-config keys that differ (``loop.frames 12 -> 20``)."""
    if not isinstance(old, Mapping):
        return "no resolved configuration stored"
    a, b = _flatten(old), _flatten(json.loads(json.dumps(new, default=str)))
    keys = sorted(k for k in set(a) | set(b) if a.get(k, "<unset>") != b.get(k, "<unset>"))
    text = ", ".join(f"{k} {a.get(k, '<unset>')} -> {b.get(k, '<unset>')}" for k in keys[:limit])
    return text + (f" (+{len(keys) - limit} more)" if len(keys) > limit else "")


def _point_config(base: Mapping[str, Any], point: SweepPoint, frames: int | None):
    data = json.loads(json.dumps(base))
    for key, value in point.overrides:
        apply_override(data, key, value)
    data["seed"] = point.seed
    if frames is not None:
        apply_override(data, "loop.frames", frames)
        burn = data.get("loop", {}).get("burn_in_frames", 100)
        if burn >= frames:
            apply_override(data, "loop.burn_in_frames", frames // 5)
    return plan_from_dict(data).config


def run_point(base: Mapping[str, Any], point: SweepPoint, frames: int | None, out_dir: str) -> dict:
    """Run one point and write its JSON result (used by every scheduler).

    Raises
    ------
    KeyboardInterrupt
        When the run was stopped (Ctrl-C, SIGTERM): the cut-short point is not written.
    """
    config = _point_config(base, point, frames)
    t0 = time.perf_counter()
    sim = Simulation(config)
    burn = config.loop.burn_in_frames
    halves = HalfExposures(sim.components.science, burn, config.loop.frames)
    result = sim.run(on_frame=halves, modal_telemetry=False)  # a point never keeps it
    if result.interrupted:
        raise KeyboardInterrupt
    summary = result.summary(burn)
    row = {
        "point_id": point.point_id,
        **dict(point.labels),
        "seed": point.seed,
        "long_exposure_strehl": summary["long_exposure_strehl"],
        "mean_strehl": summary["mean_instantaneous_strehl"],
        "residual_rms_nm": summary["residual_rms_nm_mean"],
        "residual_rms_nm_last10pct": float(
            np.mean(result.residual_rms_nm[-max(1, len(result.strehl) // 10) :])
        ),
        "long_exposure_strehl_halves": halves.strehls(),
        "photons_per_frame": [float(p) for p in sim.components.photons_per_band],
        "seconds_per_frame": result.seconds_per_frame,
        "wall_s": time.perf_counter() - t0,
        "frames": len(result.strehl),
        "empty_frames": result.empty_frames,
        "overrides": dict(point.overrides),
        "fingerprint": fingerprint(config),
        "version": __version__,
        "config": config_to_dict(config),
    }
    _write_point(Path(out_dir), row)
    return row


class HalfExposures:
    """``on_frame`` callback: the long-exposure Strehl of each half of the frames after
    burn-in, so a finished run says how far its long exposure is from converged.

    The science camera's running sum is copied once, at the middle frame; the second
    half is the final sum minus that copy.
    """

    def __init__(self, science, burn_in: int, frames: int) -> None:
        self.science = science
        # the frame count at the split: half the frames after burn-in lie before it
        self.middle = burn_in + (frames - burn_in) // 2
        self.burn_in = burn_in
        self._first: np.ndarray | None = None
        self._first_frames = 0

    def __call__(self, k: int, frames: int, strehl: float) -> None:
        if k + 1 == self.middle:
            self._first = self.science.long_exposure_sum.copy()
            self._first_frames = self.science.long_frames

    def strehls(self) -> list[float] | None:
        """``[first half, second half]`` long-exposure Strehl; None for a short run."""
        sci = self.science
        second_frames = sci.long_frames - self._first_frames
        if self._first is None or self._first_frames == 0 or second_frames <= 0:
            return None
        return [
            sci.strehl_of_sum(self._first, self._first_frames),
            sci.strehl_of_sum(sci.long_exposure_sum - self._first, second_frames),
        ]


def _write_point(out_dir: Path, row: dict) -> None:
    path = out_dir / "points" / f"{row['point_id']}.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    write_row(path, row)  # with its integrity record


def _write_tables(out_dir: Path, rows: list[dict]) -> None:
    if not rows:
        return
    skip = NESTED_KEYS
    keys = [k for k in rows[0] if k not in skip]
    for row in rows[1:]:
        keys += [k for k in row if k not in keys and k not in skip]
    with atomic_writer(out_dir / "results.csv", "w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=[*keys, "photons_per_frame"])
        writer.writeheader()
        for row in rows:
            writer.writerow(
                {
                    **{k: row.get(k, "") for k in keys},
                    "photons_per_frame": ";".join(f"{p:.6g}" for p in row["photons_per_frame"]),
                }
            )

    label_keys = [k for k in keys if k not in RESULT_KEYS]
    groups: dict[tuple, list[dict]] = {}
    for row in rows:
        groups.setdefault(tuple(str(row.get(k, "")) for k in label_keys), []).append(row)
    with atomic_writer(out_dir / "results_mean.csv", "w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow([*label_keys, *MEAN_COLUMNS])
        for labels, members in sorted(groups.items()):
            # A point without statistics (None: stopped before burn-in) is left out.
            s = np.array([m["long_exposure_strehl"] for m in members], dtype=float)
            s = s[np.isfinite(s)]
            rms = np.array([m["residual_rms_nm"] for m in members], dtype=float)
            rms = rms[np.isfinite(rms)]
            writer.writerow(
                [
                    *labels,
                    len(s),
                    f"{s.mean():.5f}" if len(s) else "",
                    f"{s.std():.5f}" if len(s) else "",
                    f"{rms.mean():.2f}" if len(rms) else "",
                    ";".join(f"{p:.6g}" for p in members[0]["photons_per_frame"]),
                    f"{np.mean([m['seconds_per_frame'] for m in members]):.5f}",
                ]
            )


def _finished(
    out_dir: Path, report: Report | None = None, fate: str = "recomputing it"
) -> dict[str, dict]:
    """Stored points by id; stray or damaged files are reported and ignored.

    A point whose integrity record does not match its content is reported by name and
    left out (so it is recomputed); one without a record (an older version's) is used
    and flagged (:data:`~soapy_pwfs.experiments.records.UNSEALED_SOURCE_KEY`).
    """
    report = report or (lambda line: None)
    done = {}
    folder = out_dir / "points"
    if not folder.is_dir():
        return done
    unsealed = 0
    for path in sorted(folder.iterdir()):
        if path.name.startswith("."):
            continue
        if not _POINT_FILE.fullmatch(path.name):
            report(f"sweep: warning: ignoring {path} (not a point file)")
            continue
        try:
            row = json.loads(path.read_text())
            if not isinstance(row, dict) or row.get("point_id") != path.stem:
                raise ValueError("not a point of this sweep")
        except (OSError, UnicodeDecodeError, ValueError) as exc:
            why = short_repr(str(exc))
            report(f"sweep: warning: recomputing {path.name}: unreadable point file ({why})")
            continue
        problem = row_problem(row)
        if problem == UNSEALED:
            unsealed += 1
            row[UNSEALED_SOURCE_KEY] = UNSEALED
        elif problem is not None:
            report(f"sweep: warning: damaged point {path.name}: {problem}; {fate}")
            continue
        done[row["point_id"]] = row
    if unsealed:
        report(_unsealed_note(unsealed, "point file(s)", folder))
    return done


def _unsealed_note(n: int, what: str, folder: Path) -> str:
    return (
        f"sweep: note: {n} {what} in {folder} have no integrity record (written before "
        "records existed): used as they are; python benchmarks/seal_result_records.py "
        f"{folder} adds them"
    )


#: How long a sweep waits for a Dask scheduler address to answer (s).
DASK_CONNECT_TIMEOUT_S = 5.0


def _check_reachable(address: str, timeout_s: float = DASK_CONNECT_TIMEOUT_S) -> None:
    """A ``tcp://``/``tls://`` Dask address must accept a connection, before any point."""
    import socket

    protocol, _, rest = address.partition("://")
    if protocol not in ("tcp", "tls"):
        return  # other transports (ucx, inproc, ws) are left to Dask
    host, colon, port = rest.rstrip("/").rpartition(":")
    if not colon or not port.isdigit() or not host:
        raise ConfigError("--scheduler", f"{address!r}: a Dask address looks like tcp://host:8786")
    try:
        with socket.create_connection((host.strip("[]"), int(port)), timeout=timeout_s):
            pass
    except (OSError, OverflowError, ValueError) as exc:
        why = getattr(exc, "strerror", None) or str(exc) or type(exc).__name__
        raise ConfigError(
            "--scheduler",
            f"cannot reach the Dask scheduler at {address} ({why}): start it "
            "('dask scheduler' on that host) or check the address",
        ) from None


def _check_scheduler(scheduler: str) -> None:
    if scheduler in ("serial", "processes"):
        return
    if scheduler != "dask" and not re.fullmatch(r"[a-z]+://\S+", scheduler):
        raise ConfigError(
            "--scheduler",
            f"unknown scheduler {scheduler!r}: use serial, processes, dask, or a Dask "
            "scheduler address such as tcp://host:8786",
        )
    try:
        import dask.distributed  # noqa: F401
    except ImportError:
        raise ConfigError(
            "--scheduler",
            f"{scheduler!r} needs dask[distributed]: pip install -e '.[dask]' "
            "(or use --scheduler processes)",
        ) from None
    if scheduler != "dask":
        _check_reachable(scheduler)


def _worker_init(sweep_pid: int) -> None:
    """Make a pool worker end when the sweep that started it dies (even by SIGKILL)."""
    with contextlib.suppress(OSError, AttributeError):
        import ctypes

        # Linux: the kernel kills this worker when its parent dies (PR_SET_PDEATHSIG).
        # The parent is the sweep (fork) or its fork server, which ends with the sweep.
        ctypes.CDLL(None, use_errno=True).prctl(1, int(signal.SIGKILL))
    parent = os.getppid()
    if not process_alive(sweep_pid):  # the sweep died before prctl took effect
        os._exit(1)
    threading.Thread(target=_watch_parent, args=(sweep_pid, parent), daemon=True).start()


def _watch_parent(sweep_pid: int, parent: int, period_s: float = 0.5) -> None:
    """Portable fallback of PR_SET_PDEATHSIG: exit when reparented or the sweep is gone."""
    while os.getppid() == parent and process_alive(sweep_pid):
        time.sleep(period_s)
    os._exit(1)  # the point in progress is unwritten (writes are atomic renames)


def _stop_pool(pool) -> None:
    """Cancel queued points and end the running workers (they record nothing)."""
    # Taken before shutdown(), which forgets them.
    processes = list((getattr(pool, "_processes", None) or {}).values())
    pool.shutdown(wait=False, cancel_futures=True)
    for process in processes:
        with contextlib.suppress(OSError, ValueError):
            process.terminate()
    for process in processes:
        with contextlib.suppress(OSError, ValueError, AssertionError):
            process.join(timeout=5)
            if process.is_alive():
                process.kill()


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
    seed_list = _seed_list(base, seeds)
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
        configs[point.point_id] = config = _point_config(base, point, frames)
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
    done, stale = _reusable_points(points, configs, _finished(out_dir, report))
    from_store = _reuse_from_store(store, points, configs, done, stale, out_dir, report)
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

    clock = _Eta(len(todo))

    def finished(row: dict, stored: bool = False) -> None:
        _write_point(out_dir, row)  # again: a remote Dask worker may not share this disk
        if store is not None and not stored:
            _store_point(store, row)
        rows.append(row)
        _write_tables(out_dir, rows)
        report(f"[{len(rows)}/{len(points)}] {_point_labels(row)}{clock.tick()}")

    if scheduler == "serial":
        # Another sweep sharing the store may have made a point since this one started,
        # or be making it now (its claim): the point is then deferred, not run twice.
        def made_meanwhile(point: SweepPoint) -> dict | None:
            row = _stored_run(store, fingerprint(configs[point.point_id]))
            return None if row is None else _relabel(row, point)

        def claim(point: SweepPoint) -> Path | bool:
            if store is None:
                return True
            return try_claim(store, fingerprint(configs[point.point_id])) or False

        _run_serial(base, todo, frames, str(out_dir), finished, made_meanwhile, claim, report)
    else:
        runner = _run_processes if scheduler == "processes" else _run_dask
        runner(scheduler, base, todo, frames, str(out_dir), finished)
    _write_tables(out_dir, rows)
    return rows


_STORE_FILE = re.compile(r"[0-9a-f]{16}\.json")


def _store_point(store: Path, row: dict) -> None:
    store.mkdir(parents=True, exist_ok=True)
    write_row(store / f"{row['fingerprint']}.json", row)  # with its integrity record


#: What a stored run must hold to be tabulated.
_STORED_KEYS = ("fingerprint", "long_exposure_strehl", "photons_per_frame", "seed", "frames")


def _stored_run(store: Path | None, fp: str) -> dict | None:
    """The stored run of fingerprint ``fp``, if the store has a sound one."""
    if store is None:
        return None
    path = store / f"{fp}.json"
    try:
        row = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, ValueError):
        return None
    if not _sound(row, fp) or row_problem(row) not in (None, UNSEALED):
        return None  # damaged: reported when the store was read, recomputed here
    return row


def _sound(row: Any, fp: str) -> bool:
    return (
        isinstance(row, dict)
        and row.get("fingerprint") == fp
        and all(k in row for k in _STORED_KEYS)
    )


def _store_rows(
    store: Path, report: Report, fate: str = "it is recomputed when a sweep needs it"
) -> dict[str, dict]:
    """Runs of a shared store by fingerprint.

    A damaged file (unreadable, incomplete, or content that does not match its
    integrity record) is reported by name, one line, with ``fate`` (what becomes of
    it), and left out; a run without a record (written before records existed) is
    taken and flagged.
    """
    rows: dict[str, dict] = {}
    if not store.is_dir():
        return rows
    unsealed = 0
    for path in sorted(store.iterdir()):
        if not _STORE_FILE.fullmatch(path.name):
            continue
        try:
            row = json.loads(path.read_text())
            if not _sound(row, path.stem):
                raise ValueError(
                    f"not a run of fingerprint {path.stem} with {', '.join(_STORED_KEYS)}"
                )
            problem = row_problem(row)
            if problem not in (None, UNSEALED):
                raise ValueError(problem)
        except (OSError, UnicodeDecodeError, ValueError) as exc:
            report(f"sweep: warning: damaged stored run {path}: {short_repr(str(exc))}; {fate}")
            continue
        if problem == UNSEALED:
            unsealed += 1
            row[UNSEALED_SOURCE_KEY] = UNSEALED
        rows[path.stem] = row
    if unsealed:
        report(_unsealed_note(unsealed, "stored run(s)", store))
    return rows


def seal_store(store: Path) -> tuple[int, int, list[str]]:
    """Add integrity records to the runs of a store written before records existed.

    A run is sealed only when its fingerprint is still the hash of its configuration
    (as :func:`fingerprint` computes it today); the others are listed, untouched.
    Returns ``(sealed, already sealed, refused)`` as
    :func:`~soapy_pwfs.experiments.records.seal_folder`.
    """

    def check(row: dict) -> str | None:
        if not _sound(row, str(row.get("fingerprint"))):
            return f"not a stored run (needs {', '.join(_STORED_KEYS)})"
        try:
            fp = fingerprint(config_from_dict(row["config"]))
        except (ConfigError, KeyError, TypeError) as exc:
            return f"its configuration does not load ({short_repr(str(exc))})"
        return None if fp == row["fingerprint"] else f"its configuration hashes to {fp}"

    return seal_folder(Path(store), lambda p: bool(_STORE_FILE.fullmatch(p.name)), check)


def _relabel(row: Mapping[str, Any], point: SweepPoint) -> dict:
    """A stored run under this sweep's point id, labels and overrides."""
    results = {
        k: v
        for k, v in row.items()
        if (k in RESULT_KEYS or k in NESTED_KEYS) and k not in ("point_id", "overrides", RECORD_KEY)
    }
    if row_problem(row) == UNSEALED:  # the flag follows the numbers wherever they go
        results[UNSEALED_SOURCE_KEY] = UNSEALED
    return {
        "point_id": point.point_id,
        **dict(point.labels),
        **results,
        "overrides": dict(point.overrides),
    }


def _reuse_from_store(store, points, configs, done, stale, out_dir, report) -> int:
    """Take the points not yet done from the shared store; returns how many."""
    if store is None:
        return 0
    rows = _store_rows(store, report)
    taken = 0
    for point in points:
        fp = fingerprint(configs[point.point_id])
        if point.point_id in done:
            if fp not in rows:  # made before this sweep had a store: share it now
                _store_point(store, done[point.point_id])
            continue
        row = rows.get(fp)
        if row is None:
            continue
        done[point.point_id] = _relabel(row, point)
        _write_point(out_dir, done[point.point_id])
        for ids in stale.values():
            if point.point_id in ids:
                ids.remove(point.point_id)
        taken += 1
    for why in [w for w, ids in stale.items() if not ids]:
        del stale[why]
    return taken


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


def _seed_list(base: Mapping[str, Any], seeds: int | Sequence[int]) -> list[int]:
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
    _check_scheduler(scheduler)


def _write_definition(out_dir, config_path, overrides, grid, variants, seed_list, frames) -> None:
    """``sweep.yaml``: what the folder holds, for people (resume reads the points)."""
    atomic_write_text(
        out_dir / "sweep.yaml",
        yaml.safe_dump(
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
        ),
    )


def _reusable_points(
    points: Sequence[SweepPoint], configs: Mapping[str, Any], stored: Mapping[str, dict]
) -> tuple[dict[str, dict], dict[str, list[str]]]:
    """Stored rows whose fingerprint matches, and why each other stored point is stale."""
    done: dict[str, dict] = {}
    stale: dict[str, list[str]] = {}
    for point in points:
        row = stored.get(point.point_id)
        if row is None:
            continue
        config = configs[point.point_id]
        if row.get("fingerprint") == fingerprint(config):
            done[point.point_id] = _relabel(row, point)  # a renamed curve: its new name
            continue
        if "fingerprint" not in row:
            why = "no fingerprint (written by an older version)"
        elif row.get("version") != __version__:
            why = f"version {row.get('version')} -> {__version__}"
        else:
            why = _differences(row.get("config"), config_to_dict(config)) or "settings changed"
        stale.setdefault(why, []).append(point.point_id)
    return done, stale


_UNLABELLED = frozenset(
    {
        "point_id",
        "mean_strehl",
        "residual_rms_nm_last10pct",
        "wall_s",
        "frames",
        "seconds_per_frame",
        "fingerprint",
        "version",
        "empty_frames",
    }
)


def _point_labels(row: Mapping[str, Any]) -> str:
    """``key=value`` of the grid coordinates of a finished row."""
    return ", ".join(f"{k}={row[k]}" for k in row if k not in NESTED_KEYS and k not in _UNLABELLED)


#: How often a serial sweep looks for runs that other processes are computing (s).
CLAIM_POLL_S = 5.0


def _run_serial(
    base, todo, frames, out_dir, finished, made_meanwhile, claim, report: Report
) -> None:
    """Run ``todo`` in order; points claimed by another process go last, and are taken
    from the store once it has them (or run here if their claim goes stale)."""
    pending = list(todo)
    waiting_for = 0  # reported once per change, not at every poll
    while pending:
        deferred = []
        for point in pending:
            row = made_meanwhile(point)
            if row is not None:
                finished(row, stored=True)
                continue
            held = claim(point)
            if held is False:
                deferred.append(point)
                continue
            try:
                # stored between the look above and the claim: take it
                row = made_meanwhile(point)
                if row is not None:
                    finished(row, stored=True)
                else:
                    finished(run_point(base, point, frames, out_dir))
            finally:
                release(held if isinstance(held, Path) else None)
        if len(deferred) == len(pending):
            if len(deferred) != waiting_for:
                report(
                    f"sweep: waiting for {len(deferred)} run(s) that another process is "
                    f"computing (claims in {CLAIMS_FOLDER}/ of the store)"
                )
                waiting_for = len(deferred)
            time.sleep(CLAIM_POLL_S)
        pending = deferred


def _run_processes(scheduler, base, todo, frames, out_dir, finished) -> None:
    pool = ProcessPoolExecutor(
        max_workers=max(1, (os.cpu_count() or 2) // 2),
        initializer=_worker_init,
        initargs=(os.getpid(),),
    )
    try:
        futures = [pool.submit(run_point, base, p, frames, out_dir) for p in todo]
        for future in as_completed(futures):
            finished(future.result())
    except BaseException:
        _stop_pool(pool)
        raise
    pool.shutdown(wait=True)


def _run_dask(scheduler, base, todo, frames, out_dir, finished) -> None:
    # dask is imported only here: serial and process sweeps never pay its start-up.
    from dask.distributed import Client, LocalCluster
    from dask.distributed import as_completed as dask_as_completed

    cluster = LocalCluster(n_workers=1, threads_per_worker=1) if scheduler == "dask" else None
    try:
        with Client(cluster if cluster is not None else scheduler) as client:
            futures = [client.submit(run_point, base, p, frames, out_dir, pure=False) for p in todo]
            try:
                for future in dask_as_completed(futures):
                    finished(future.result())
            except BaseException:
                client.cancel(futures)  # interrupted: no worker goes on computing
                raise
    finally:
        if cluster is not None:
            cluster.close()
