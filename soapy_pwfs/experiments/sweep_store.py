"""The store shared between sweeps: one ``<fingerprint>.json`` per finished run.

A point whose fully resolved configuration any sweep using the same store has
already run is taken from it (:func:`reuse_from_store`, relabelled with this
sweep's labels) instead of run again; every point a sweep finishes is added to it.
A damaged stored run is reported by name and left out; :func:`seal_store` adds
integrity records to the runs of a store written before records existed.
"""

from __future__ import annotations

import json
import re
from collections.abc import Callable
from pathlib import Path
from typing import Any

from soapy_pwfs.config.loader import config_from_dict
from soapy_pwfs.config.strict_yaml import short_repr
from soapy_pwfs.errors import ConfigError
from soapy_pwfs.experiments.records import (
    UNSEALED,
    UNSEALED_SOURCE_KEY,
    row_problem,
    seal_folder,
    unsealed_note,
    write_row,
)
from soapy_pwfs.experiments.sweep_point import fingerprint, write_point
from soapy_pwfs.experiments.sweep_tables import relabel

__all__ = ["seal_store"]

Report = Callable[[str], None]


_STORE_FILE = re.compile(r"[0-9a-f]{16}\.json")


def store_point(store: Path, row: dict) -> None:
    store.mkdir(parents=True, exist_ok=True)
    write_row(store / f"{row['fingerprint']}.json", row)  # with its integrity record


#: What a stored run must hold to be tabulated.
_STORED_KEYS = ("fingerprint", "long_exposure_strehl", "photons_per_frame", "seed", "frames")


def stored_run(store: Path | None, fp: str) -> dict | None:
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


def store_rows(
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
        report(unsealed_note(unsealed, "stored run(s)", store))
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


def reuse_from_store(store, points, configs, done, stale, out_dir, report) -> int:
    """Take the points not yet done from the shared store; returns how many."""
    if store is None:
        return 0
    rows = store_rows(store, report)
    taken = 0
    for point in points:
        fp = fingerprint(configs[point.point_id])
        if point.point_id in done:
            if fp not in rows:  # made before this sweep had a store: share it now
                store_point(store, done[point.point_id])
            continue
        row = rows.get(fp)
        if row is None:
            continue
        done[point.point_id] = relabel(row, point)
        write_point(out_dir, done[point.point_id])
        for ids in stale.values():
            if point.point_id in ids:
                ids.remove(point.point_id)
        taken += 1
    for why in [w for w, ids in stale.items() if not ids]:
        del stale[why]
    return taken
