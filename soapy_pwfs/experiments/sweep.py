"""Parameter sweeps with resumable results, serial, on local processes or on Dask.

A sweep is a base configuration, a grid (dotted key -> values, plus optional named
*variants*, each a set of overrides applied together) and a number of atmospheres
(seeds). Every grid point is written to ``points/<id>.json`` as soon as it finishes
(atomic rename); a resumed sweep skips points whose file exists. ``results.csv`` holds
one row per finished point and ``results_mean.csv`` the mean and standard deviation
over seeds; both are rewritten after every point, so an interrupted sweep loses at most
the points that were running.
"""

from __future__ import annotations

import csv
import hashlib
import itertools
import json
import os
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from soapy_pwfs.config.loader import apply_override, config_from_dict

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
    return config_from_dict(data)


def run_point(base: Mapping[str, Any], point: SweepPoint, frames: int | None, out_dir: str) -> dict:
    """Run one point and write its JSON result (used by every scheduler)."""
    import time

    import numpy as np

    from soapy_pwfs.loop import Simulation

    config = _point_config(base, point, frames)
    t0 = time.perf_counter()
    sim = Simulation(config)
    result = sim.run()
    burn = config.loop.burn_in_frames
    row = {
        "point_id": point.point_id,
        **dict(point.labels),
        "seed": point.seed,
        "long_exposure_strehl": result.long_exposure_strehl,
        "mean_strehl": float(np.mean(result.strehl[burn:])),
        "residual_rms_nm": float(np.mean(result.residual_rms_nm[burn:])),
        "residual_rms_nm_last10pct": float(
            np.mean(result.residual_rms_nm[-max(1, len(result.strehl) // 10) :])
        ),
        "photons_per_frame": [float(p) for p in sim.components.photons_per_band],
        "seconds_per_frame": result.seconds_per_frame,
        "wall_s": time.perf_counter() - t0,
        "frames": len(result.strehl),
        "overrides": dict(point.overrides),
    }
    path = Path(out_dir) / "points" / f"{point.point_id}.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(json.dumps(row, indent=1, default=str))
    tmp.replace(path)
    return row


def _write_tables(out_dir: Path, rows: list[dict]) -> None:
    import numpy as np

    if not rows:
        return
    skip = {"overrides", "photons_per_frame"}
    keys = [k for k in rows[0] if k not in skip]
    for row in rows[1:]:
        keys += [k for k in row if k not in keys and k not in skip]
    tmp = out_dir / ".results.csv.tmp"
    with open(tmp, "w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=[*keys, "photons_per_frame"])
        writer.writeheader()
        for row in rows:
            writer.writerow(
                {
                    **{k: row.get(k, "") for k in keys},
                    "photons_per_frame": ";".join(f"{p:.6g}" for p in row["photons_per_frame"]),
                }
            )
    tmp.replace(out_dir / "results.csv")

    label_keys = [
        k
        for k in keys
        if k
        not in {
            "point_id",
            "seed",
            "long_exposure_strehl",
            "mean_strehl",
            "residual_rms_nm",
            "residual_rms_nm_last10pct",
            "seconds_per_frame",
            "wall_s",
            "frames",
        }
    ]
    groups: dict[tuple, list[dict]] = {}
    for row in rows:
        groups.setdefault(tuple(str(row.get(k, "")) for k in label_keys), []).append(row)
    tmp = out_dir / ".results_mean.csv.tmp"
    with open(tmp, "w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow([*label_keys, *MEAN_COLUMNS])
        for labels, members in sorted(groups.items()):
            s = np.array([m["long_exposure_strehl"] for m in members])
            writer.writerow(
                [
                    *labels,
                    len(members),
                    f"{s.mean():.5f}",
                    f"{s.std():.5f}",
                    f"{np.mean([m['residual_rms_nm'] for m in members]):.2f}",
                    ";".join(f"{p:.6g}" for p in members[0]["photons_per_frame"]),
                    f"{np.mean([m['seconds_per_frame'] for m in members]):.5f}",
                ]
            )
    tmp.replace(out_dir / "results_mean.csv")


def _finished(out_dir: Path) -> dict[str, dict]:
    done = {}
    for path in (out_dir / "points").glob("*.json"):
        try:
            row = json.loads(path.read_text())
        except (OSError, json.JSONDecodeError):
            continue  # a torn file is recomputed
        done[row["point_id"]] = row
    return done


def run_sweep(
    config_path: str | Path,
    grid: Mapping[str, Sequence[Any]],
    seeds: int | Sequence[int] = 4,
    out_dir: str | Path = "runs/sweep",
    frames: int | None = None,
    variants: Mapping[str, Mapping[str, Any]] | None = None,
    scheduler: str = "serial",
    progress: Report | None = None,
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
        Receives one line per finished point.
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    base = yaml.safe_load(Path(config_path).read_text()) or {}
    base_seed = int(base.get("seed", 1))
    seed_list = list(range(base_seed, base_seed + seeds)) if isinstance(seeds, int) else list(seeds)
    points = expand_grid(grid, variants, seed_list)
    # Validate every point before running any: a typo must not surface after hours.
    for point in points:
        _point_config(base, point, frames)
    (out_dir / "sweep.yaml").write_text(
        yaml.safe_dump(
            {
                "config": str(config_path),
                "grid": {k: list(v) for k, v in grid.items()},
                "variants": {k: dict(v) for k, v in (variants or {}).items()},
                "seeds": seed_list,
                "frames": frames,
            },
            sort_keys=False,
        )
    )
    done = _finished(out_dir)
    todo = [p for p in points if p.point_id not in done]
    report = progress or (lambda line: None)
    report(
        f"sweep: {len(points)} points, {len(points) - len(todo)} already done, "
        f"{len(todo)} to run ({scheduler})"
    )
    rows = [done[p.point_id] for p in points if p.point_id in done]

    def finished(row: dict) -> None:
        path = out_dir / "points" / f"{row['point_id']}.json"
        if not path.exists():  # a remote Dask worker may not share this filesystem
            path.parent.mkdir(parents=True, exist_ok=True)
            tmp = path.with_name(f".{path.name}.tmp")
            tmp.write_text(json.dumps(row, indent=1, default=str))
            tmp.replace(path)
        rows.append(row)
        _write_tables(out_dir, rows)
        labels = ", ".join(
            f"{k}={row[k]}"
            for k in row
            if k
            not in {
                "point_id",
                "overrides",
                "photons_per_frame",
                "mean_strehl",
                "residual_rms_nm_last10pct",
                "wall_s",
                "frames",
                "seconds_per_frame",
            }
        )
        report(f"[{len(rows)}/{len(points)}] {labels}")

    if scheduler == "serial":
        for point in todo:
            finished(run_point(base, point, frames, str(out_dir)))
    elif scheduler == "processes":
        from concurrent.futures import ProcessPoolExecutor, as_completed

        with ProcessPoolExecutor(max_workers=max(1, (os.cpu_count() or 2) // 2)) as pool:
            futures = [pool.submit(run_point, base, p, frames, str(out_dir)) for p in todo]
            for future in as_completed(futures):
                finished(future.result())
    else:
        try:
            from dask.distributed import Client, LocalCluster, as_completed
        except ImportError as exc:
            raise RuntimeError(
                "the dask scheduler needs dask[distributed]: pip install -e '.[dask]'"
            ) from exc
        cluster = LocalCluster(n_workers=1, threads_per_worker=1) if scheduler == "dask" else None
        with Client(cluster if cluster is not None else scheduler) as client:
            futures = [
                client.submit(run_point, base, p, frames, str(out_dir), pure=False) for p in todo
            ]
            for future in as_completed(futures):
                finished(future.result())
        if cluster is not None:
            cluster.close()
    _write_tables(out_dir, rows)
    return rows
