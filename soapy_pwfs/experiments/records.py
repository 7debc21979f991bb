"""Integrity records of result rows: sweep point files and the runs of a shared store.

A cache entry carries a checksum and is recomputed when damaged; a result row must not
be trusted less. Every row the package writes (``points/<id>.json`` of a sweep,
``<fingerprint>.json`` of a store such as ``results/paper/store``) carries

    "integrity": {"sha256": "<SHA-256 of the row's canonical JSON without this key>"}

The canonical JSON is the row's JSON text re-read (so what is hashed is exactly what
the file holds), dumped with sorted keys and no spaces; floats keep their shortest
round-trip repr, so writing, reading and re-hashing agree to the bit. On read a row is
``SEALED`` (record matches), ``UNSEALED`` (no record: written before records existed;
readable, and flagged) or damaged (record does not match, or is malformed: the caller
reports it by name and recomputes it). :func:`seal_folder` adds the record to the rows
of an old folder without changing anything else in them.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from soapy_pwfs.runtime.cache import atomic_write_text

#: Key of the integrity record in a row.
RECORD_KEY = "integrity"
#: What :func:`row_problem` returns for a row written before records existed.
UNSEALED = "no integrity record"
#: Key a row taken from an unsealed one carries, so the flag follows it (not a column).
UNSEALED_SOURCE_KEY = "integrity_note"


def _canonical(row: Mapping[str, Any]) -> bytes:
    body = {k: v for k, v in row.items() if k != RECORD_KEY}
    return json.dumps(body, sort_keys=True, separators=(",", ":"), allow_nan=True).encode()


def row_checksum(row: Mapping[str, Any]) -> str:
    """SHA-256 (hex) of ``row`` without its record, in canonical JSON."""
    return hashlib.sha256(_canonical(row)).hexdigest()


def sealed(row: Mapping[str, Any]) -> dict[str, Any]:
    """``row`` as it will be read back (JSON round trip), with its integrity record."""
    plain = json.loads(json.dumps(dict(row), default=str))
    plain.pop(RECORD_KEY, None)
    plain[RECORD_KEY] = {"sha256": row_checksum(plain)}
    return plain


def row_text(row: Mapping[str, Any]) -> str:
    """The file text of a sealed ``row`` (the layout every row file has)."""
    return json.dumps(sealed(row), indent=1)


def write_row(path: Path, row: Mapping[str, Any]) -> None:
    """Write ``row`` with its record, atomically."""
    atomic_write_text(path, row_text(row))


def row_problem(row: Mapping[str, Any]) -> str | None:
    """None for a sound sealed row, :data:`UNSEALED`, or what is wrong with the record."""
    record = row.get(RECORD_KEY)
    if record is None:
        return UNSEALED
    if not isinstance(record, Mapping) or not isinstance(record.get("sha256"), str):
        return "its integrity record is malformed"
    if record["sha256"] != row_checksum(row):
        return "its content does not match its integrity record (modified or damaged)"
    return None


def seal_folder(
    folder: Path,
    names: Callable[[Path], bool],
    check: Callable[[dict], str | None] | None = None,
) -> tuple[int, int, list[str]]:
    """Add the integrity record to every unsealed row file of ``folder``.

    Parameters
    ----------
    folder : pathlib.Path
        A store or a sweep's ``points`` folder.
    names : callable
        Which files are row files (by path).
    check : callable, optional
        Returns why a row must not be sealed (e.g. its fingerprint does not match its
        configuration), or None; such rows are left as they are and listed.

    Returns
    -------
    (sealed, already, refused)
        Rows given a record, rows that had a sound one, and ``"name: why"`` of the rows
        left alone (unreadable, damaged record, refused by ``check``).
    """
    n_sealed = n_already = 0
    refused: list[str] = []
    for path in sorted(Path(folder).iterdir()):
        if not path.is_file() or not names(path):
            continue
        try:
            row = json.loads(path.read_text())
            if not isinstance(row, dict):
                raise ValueError("not a JSON object")
        except (OSError, UnicodeDecodeError, ValueError) as exc:
            refused.append(f"{path.name}: unreadable ({exc})")
            continue
        problem = row_problem(row)
        if problem is None:
            n_already += 1
            continue
        if problem != UNSEALED:
            refused.append(f"{path.name}: {problem}")
            continue
        why = check(row) if check is not None else None
        if why:
            refused.append(f"{path.name}: {why}")
            continue
        write_row(path, row)
        n_sealed += 1
    return n_sealed, n_already, refused


def unsealed_note(n: int, what: str, folder: Path) -> str:
    """The note a sweep reports for ``n`` rows without an integrity record in ``folder``."""
    return (
        f"sweep: note: {n} {what} in {folder} have no integrity record (written before "
        "records existed): used as they are; python benchmarks/seal_result_records.py "
        f"{folder} adds them"
    )
