"""Studies with tables of record: ``energy-resolution``, ``trade`` and ``dispersion``."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from soapy_pwfs.errors import ConfigError
from soapy_pwfs.interfaces import preflight


def cmd_energy_resolution(args) -> int:
    """Noise-equivalent magnitudes an MKID's energy bins gain over a broadband CCD
    (and, with --loops, the closed loops that check them)."""
    from soapy_pwfs.analysis.energy_resolution import (
        check_study,
        format_gain_table,
        load_study,
        loop_figure,
        loop_gain_lines,
        noise_table,
        write_noise_table,
    )
    from soapy_pwfs.experiments.energy_resolution_loops import run_loops
    from soapy_pwfs.experiments.records import write_row

    study = load_study(args.study)
    check_study(study, args.magnitude, args.loops)
    out = Path(args.out)
    preflight.check_output_dir(out)

    def report(line: str) -> None:
        print(line, file=sys.stderr)

    rows = noise_table(study, args.magnitude, report=report)
    for path in write_noise_table(rows, study, out, args.magnitude, write_row):
        print(f"wrote {path}")
    print("\n".join(format_gain_table(rows, study)))
    if args.loops:
        store = Path(args.store) if args.store else None
        loop_rows = run_loops(study, out / "loops", report, store, args.scheduler)
        lines = loop_gain_lines(loop_rows)
        (out / "loop_gain.md").write_text("\n".join(lines) + "\n")
        print("\n".join(lines))
        print(f"wrote {out / 'loop_gain.md'}")
        print(f"wrote {loop_figure(loop_rows, out / 'loop_strehl.png')}")
    return 0


def cmd_trade(args) -> int:
    """The detector trade's noise table: every layout, star and magnitude through its
    own weighted reconstructor, and the equal-noise magnitude shifts (resumable)."""
    from soapy_pwfs.experiments.detector_trade import (
        check_trade_study,
        compute_rows,
        finished_rows,
        load_trade_study,
        read_sealed_row,
    )
    from soapy_pwfs.experiments.records import write_row
    from soapy_pwfs.experiments.trade_tables import format_shift_table, write_trade_tables

    study = load_trade_study(args.study)
    count = check_trade_study(study)
    out = Path(args.out)
    preflight.check_output_dir(out)
    rows_dir = out / "rows"
    print(f"trade: {count} configurations resolved; finished rows in {rows_dir}", file=sys.stderr)

    def report(line: str) -> None:
        print(line, file=sys.stderr)

    if args.loops:
        return _trade_loops(study, out, args, report)
    if args.tables_only:
        rows = finished_rows(study, rows_dir, read_sealed_row)
        if not rows:
            raise ConfigError("--tables-only", f"no finished rows in {rows_dir}")
    else:
        rows = compute_rows(study, rows_dir, None, report, write_row, read_sealed_row)
    for path in write_trade_tables(rows, study, out):
        print(f"wrote {path}")
    print("\n".join(format_shift_table(rows, study)))
    for label in study.compare_with:
        print("\n" + "\n".join(format_shift_table(rows, study, label)))
    return 0


def _trade_loops(study, out: Path, args, report) -> int:
    """``trade --loops``: the closed loops (a resumable sweep in OUT/loops) and their
    Strehl-level table."""
    from soapy_pwfs.experiments.trade_loops import (
        check_loops,
        format_crossing_table,
        read_loop_rows,
        run_trade_loops,
        write_loop_tables,
    )

    check_loops(study)
    sweep_dir = out / "loops"
    if args.tables_only:
        rows = read_loop_rows(sweep_dir)
    else:
        rows = run_trade_loops(study, sweep_dir, report, args.scheduler)
    for path in write_loop_tables(rows, study, out):
        print(f"wrote {path}")
    print("\n".join(format_crossing_table(rows, study)))
    return 0


def cmd_dispersion(args) -> int:
    """Chromatic pupil offset versus wavelength of prism designs (table + figure)."""
    from soapy_pwfs.analysis.bin_registration_study import (
        compute_bin_registration,
        format_bin_registration,
        write_bin_registration,
    )
    from soapy_pwfs.analysis.dispersion_study import (
        compute_study,
        format_summary,
        load_study,
        write_study,
    )

    study = load_study(args.config)
    preflight.check_output_dir(Path(args.out))
    result = compute_study(study)
    bins = compute_bin_registration(study)
    paths = write_study(study, result, Path(args.out))
    paths += write_bin_registration(study, bins, Path(args.out))
    for line in format_summary(result, study.limit_px) + format_bin_registration(study, bins):
        print(line)
    for path in paths:
        print(f"wrote {path}")
    return 0


def add_dispersion_command(sub, common: argparse.ArgumentParser) -> None:
    """``soapy_pwfs dispersion``."""
    p = sub.add_parser(
        "dispersion",
        parents=[common],
        help="chromatic pupil offset vs wavelength of prism designs (CSV + PNG)",
    )
    p.add_argument("config", help="study YAML, or the shipped name dispersion/designs")
    p.add_argument("--out", default="runs/dispersion", help="output folder")
    p.set_defaults(func=cmd_dispersion)


def add_energy_resolution_command(sub, common: argparse.ArgumentParser) -> None:
    """``soapy_pwfs energy-resolution``."""
    p = sub.add_parser(
        "energy-resolution",
        parents=[common],
        help="magnitudes an MKID's energy bins gain over a broadband CCD, against R",
    )
    p.add_argument("study", help="study YAML, or the shipped name broadband/energy_resolution")
    p.add_argument("--out", default="runs/energy_resolution", help="output folder")
    p.add_argument(
        "--magnitude", type=float, default=12.0, help="guide-star magnitude of the noise table"
    )
    p.add_argument("--loops", action="store_true", help="also run the study's closed loops (long)")
    p.add_argument(
        "--scheduler",
        default="serial",
        help="closed loops on: serial, processes, dask, or a Dask scheduler address",
    )
    p.add_argument(
        "--store",
        help="folder of finished runs shared between sweeps (two commands with one store "
        "split the closed loops between them)",
    )
    p.set_defaults(func=cmd_energy_resolution)


def add_trade_command(sub, common: argparse.ArgumentParser) -> None:
    """``soapy_pwfs trade``."""
    p = sub.add_parser(
        "trade",
        parents=[common],
        help="what an MKID buys a pyramid against EMCCD / e-APD layouts: the noise table",
    )
    p.add_argument("study", help="study YAML, or the shipped name trade/detectors_8m")
    p.add_argument("--out", default="runs/trade", help="output folder (rows/ resume a stopped run)")
    p.add_argument(
        "--tables-only",
        action="store_true",
        help="write the tables and figure from the rows already finished (compute nothing)",
    )
    p.add_argument(
        "--loops",
        action="store_true",
        help="run the study's closed loops instead (its loops: section; a resumable sweep "
        "in OUT/loops) and write the magnitude at each Strehl level",
    )
    p.add_argument(
        "--scheduler",
        default="serial",
        help="--loops on: serial, processes, dask, or a Dask scheduler address",
    )
    p.set_defaults(func=cmd_trade)
