"""Add integrity records to result rows written before records existed (issue 22).

A store (``results/paper/store``) or a sweep's ``points/`` folder written by an older
version holds rows without an ``integrity`` record: they are read, and flagged as
"no integrity record". This adds the record to each such row, leaving every other byte
of the file as it was (the same JSON layout), so fingerprints and numbers are
unchanged. A stored run is sealed only when its fingerprint is still the hash of its
configuration; a row that is unreadable, already damaged or refused is listed and left
alone. Rows are sealed as they are: run this on files you trust (for the committed
store: its content as committed, checked by git).

    python benchmarks/seal_result_records.py results/paper/store
    python benchmarks/seal_result_records.py runs/sweep/points
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from soapy_pwfs.experiments.records import seal_folder
from soapy_pwfs.experiments.sweep_resume import _POINT_FILE
from soapy_pwfs.experiments.sweep_store import seal_store


def main(argv: list[str] | None = None) -> int:
    """Seal the folders named on the command line; returns 1 if any row was refused."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("folders", nargs="+", type=Path, help="a store or a points/ folder")
    args = parser.parse_args(argv)
    status = 0
    for folder in args.folders:
        if not folder.is_dir():
            print(f"{folder}: not a folder", file=sys.stderr)
            status = 1
            continue
        if folder.name == "points":
            done = seal_folder(folder, lambda p: bool(_POINT_FILE.fullmatch(p.name)))
        else:
            done = seal_store(folder)
        sealed, already, refused = done
        print(f"{folder}: sealed {sealed}, already sealed {already}, refused {len(refused)}")
        for line in refused:
            print(f"  refused {line}", file=sys.stderr)
        status = status or (1 if refused else 0)
    return status


if __name__ == "__main__":
    sys.exit(main())
