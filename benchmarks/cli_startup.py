"""``soapy_pwfs --help`` and a 5-frame ``run``: this checkout against another, in one run.

    python benchmarks/cli_startup.py --before /path/to/other/checkout [--repeats 7]

Each command runs as a whole process, the two checkouts in turn (A B A B ...), and the
medians and the median of the pair-by-pair ratios are printed (and written as JSON with
``--out``). The other checkout is imported from its source tree (no install needed);
both runs of ``run`` share one cache folder, filled by a warm-up, so the 5 frames and
the set-up around them are timed, not the calibration.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parents[1]
#: Runs the package of the checkout given first, not the installed one.
RUNNER = (
    "import sys; sys.meta_path = [f for f in sys.meta_path if 'editable' not in "
    "repr(f).lower()]; sys.path.insert(0, sys.argv.pop(1)); import soapy_pwfs; "
    "assert soapy_pwfs.__file__.startswith(sys.path[0]); from soapy_pwfs.cli import main; "
    "sys.exit(main())"
)


def command(tree: Path, *args: str) -> list[str]:
    """The command line that runs ``soapy_pwfs ARGS`` from checkout ``tree``: this one as
    installed (``python -m soapy_pwfs``, what a user runs), another from its source tree
    (it needs ``soapy_pwfs/_conf`` there: a link to its ``conf/``)."""
    if tree == HERE:
        return [sys.executable, "-m", "soapy_pwfs", *args]
    return [sys.executable, "-c", RUNNER, str(tree), *args]


def seconds(cmd: list[str], env: dict) -> float:
    t0 = time.perf_counter()
    done = subprocess.run(cmd, env=env, capture_output=True, text=True, cwd="/")
    if done.returncode != 0:
        raise SystemExit(f"{' '.join(cmd[2:])} failed: {done.stderr[-500:]}")
    return time.perf_counter() - t0


def pair(before: Path, after: Path, args: list[str], env: dict, repeats: int) -> dict:
    """Medians of each checkout and of the after / before ratios, runs interleaved."""
    b_times, a_times = [], []
    seconds(command(before, *args), env)  # warm-ups (imports cached by the system)
    seconds(command(after, *args), env)
    for _ in range(repeats):
        b_times.append(seconds(command(before, *args), env))
        a_times.append(seconds(command(after, *args), env))
    ratios = [a / b for a, b in zip(a_times, b_times, strict=True)]
    return {
        "before_s": statistics.median(b_times),
        "after_s": statistics.median(a_times),
        "ratio_after_over_before": statistics.median(ratios),
        "ratio_min": min(ratios),
        "ratio_max": max(ratios),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--before", required=True, help="the other checkout (its root)")
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--out", help="JSON result file")
    args = parser.parse_args()
    before = Path(args.before).resolve()
    with tempfile.TemporaryDirectory() as scratch:
        env = dict(os.environ, SOAPY_PWFS_CACHE=scratch)
        config = str(HERE / "conf" / "pwfs_1700.yaml")
        run = ["run", config, "--frames", "5", "--no-figures", "--out", str(Path(scratch) / "r")]
        run += ["--set", "numerics.fft_planner=estimate"]
        result = {
            "machine": f"{os.cpu_count()} cores, {sys.platform}",
            "help": pair(before, HERE, ["--help"], env, args.repeats),
            "run_5_frames": pair(before, HERE, run, env, args.repeats),
        }
    print(json.dumps(result, indent=2))
    if args.out:
        Path(args.out).write_text(json.dumps(result, indent=2) + "\n")


if __name__ == "__main__":
    main()
