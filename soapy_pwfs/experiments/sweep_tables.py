"""A sweep's result rows and tables: ``results.csv``, ``results_mean.csv``, labels.

A row holds a point's grid labels (its coordinates: axis values, variant) and its
results and bookkeeping (:data:`RESULT_KEYS`); nested values (:data:`NESTED_KEYS`)
stay out of the CSV. ``results.csv`` has one row per finished point,
``results_mean.csv`` the mean and spread over seeds of each set of labels. A row
made for another point (a stored run, a renamed curve) is relabelled with
:func:`relabel`.
"""

from __future__ import annotations

import csv
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from soapy_pwfs.experiments.records import (
    RECORD_KEY,
    UNSEALED,
    UNSEALED_SOURCE_KEY,
    row_problem,
)
from soapy_pwfs.experiments.sweep_grid import SweepPoint
from soapy_pwfs.runtime.cache import atomic_writer

__all__ = ["MEAN_COLUMNS", "NESTED_KEYS", "RESULT_KEYS"]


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


def write_tables(out_dir: Path, rows: list[dict]) -> None:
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


def relabel(row: Mapping[str, Any], point: SweepPoint) -> dict:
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


def point_labels(row: Mapping[str, Any]) -> str:
    """``key=value`` of the grid coordinates of a finished row."""
    return ", ".join(f"{k}={row[k]}" for k in row if k not in NESTED_KEYS and k not in _UNLABELLED)
