"""Execute a notebook with nbclient, failing on the first cell that raises.

Usage: python .ci/execute_notebook.py NOTEBOOK [TIMEOUT_S]. The kernel runs in a fresh
temporary folder (removed afterwards), so relative paths in the notebook cannot write
into the checkout; the executed copy is not saved (the notebook stays output-free in
git).
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

import nbclient
import nbformat


def main(argv: list[str]) -> int:
    path = Path(argv[0]).resolve()
    timeout_s = int(argv[1]) if len(argv) > 1 else 600
    notebook = nbformat.read(path, as_version=4)
    start = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="notebook_cwd_") as cwd:
        client = nbclient.NotebookClient(
            notebook,
            timeout=timeout_s,
            kernel_name="python3",
            resources={"metadata": {"path": cwd}},
        )
        try:
            client.execute()
        except nbclient.exceptions.CellExecutionError as exc:
            print(f"{path.name}: a cell failed:\n{exc}", file=sys.stderr)
            return 1
    cells = sum(c.cell_type == "code" for c in notebook.cells)
    print(f"{path.name}: {cells} code cells executed in {time.perf_counter() - start:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
