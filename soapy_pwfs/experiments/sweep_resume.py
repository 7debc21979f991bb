"""Resuming a sweep: the points its folder holds and which of them still hold.

Every finished point is ``points/<id>.json`` with its integrity record. A resumed
sweep reads them (:func:`finished_points`: a stray, unreadable or damaged file is reported
by name and recomputed; one written before records existed is used and flagged) and
reuses a point only when its fingerprint matches the point's configuration today
(:func:`reusable_points`), saying why each other one is recomputed.
"""

from __future__ import annotations

import json
import re
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

from soapy_pwfs._version import __version__
from soapy_pwfs.config.loader import config_to_dict
from soapy_pwfs.config.strict_yaml import short_repr
from soapy_pwfs.experiments.records import UNSEALED, UNSEALED_SOURCE_KEY, row_problem, unsealed_note
from soapy_pwfs.experiments.sweep_grid import SweepPoint
from soapy_pwfs.experiments.sweep_point import fingerprint
from soapy_pwfs.experiments.sweep_tables import relabel

Report = Callable[[str], None]


_POINT_FILE = re.compile(r"[0-9a-f]{12}\.json")


def finished_points(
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
        report(unsealed_note(unsealed, "point file(s)", folder))
    return done


def reusable_points(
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
            done[point.point_id] = relabel(row, point)  # a renamed curve: its new name
            continue
        if "fingerprint" not in row:
            why = "no fingerprint (written by an older version)"
        elif row.get("version") != __version__:
            why = f"version {row.get('version')} -> {__version__}"
        else:
            why = _differences(row.get("config"), config_to_dict(config)) or "settings changed"
        stale.setdefault(why, []).append(point.point_id)
    return done, stale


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
