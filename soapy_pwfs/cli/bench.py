"""``soapy_pwfs bench``: speed and memory."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from soapy_pwfs.cli.common import EXIT_OK, UsageError, load_plan_of
from soapy_pwfs.interfaces import preflight

DEFAULT_BENCH_OUT = "benchmarks/results/bench.json"


def cmd_bench(args) -> int:
    """Run the benchmark suite."""
    from soapy_pwfs.bench import run_benchmarks, run_stream_benchmark

    if args.config is not None:
        load_plan_of(args)  # a bad configuration fails now, not inside a timed subprocess
    if getattr(args, "stream", False):
        out = args.out if args.out != DEFAULT_BENCH_OUT else "benchmarks/results/bench_stream.json"
        preflight.check_output_file(Path(out), suffixes=(".json",))
        result = run_stream_benchmark(out, report=lambda line: print(line, file=sys.stderr))
        print(json.dumps(result["summary"], indent=2))
        return EXIT_OK
    if args.case is not None:
        from soapy_pwfs.bench.suite import run_named_case

        if args.config is not None or args.quick or args.peers:
            raise UsageError(
                "--case", "runs one named case alone: give no CONFIG, --quick or --peers"
            )
        out = (
            args.out
            if args.out != DEFAULT_BENCH_OUT
            else f"benchmarks/results/bench_{args.case}.json"
        )
        preflight.check_output_file(Path(out), suffixes=(".json",))
        result = run_named_case(args.case, out, report=lambda line: print(line, file=sys.stderr))
        print(json.dumps(result["summary"], indent=2))
        return EXIT_OK if "error" not in result["summary"] else 1
    preflight.check_output_file(Path(args.out), suffixes=(".json",))
    result = run_benchmarks(
        args.config,
        quick=args.quick,
        out=args.out,
        peers=args.peers,
        report=lambda line: print(line, file=sys.stderr),
    )
    print(json.dumps(result["summary"], indent=2))
    return 0


def add_bench_command(sub, common: argparse.ArgumentParser) -> None:
    """``soapy_pwfs bench``."""
    p = sub.add_parser("bench", parents=[common], help="measure speed and memory (writes JSON)")
    p.add_argument(
        "config",
        nargs="?",
        default=None,
        help="configuration to time, a path or a shipped name (optional)",
    )
    p.add_argument("--quick", action="store_true", help="small sizes only (a minute)")
    p.add_argument("--peers", action="store_true", help="also time OOPAO/SPECULA if installed")
    p.add_argument("--out", default=DEFAULT_BENCH_OUT, help="JSON result file")
    p.add_argument(
        "--stream",
        action="store_true",
        help="only the photon-stream case: stream vs frame mode at mag 6-8 "
        "(writes benchmarks/results/bench_stream.json)",
    )
    p.add_argument(
        "--case",
        choices=("elt",),
        help="one named case alone: elt = the 39 m MKID pyramid of conf/elt_xao_mkid.yaml "
        "(set-up, calibration, 40 loop frames; the calibration is cached: a second run "
        "reads it) -> benchmarks/results/bench_elt.json",
    )
    p.set_defaults(func=cmd_bench)
