"""Figures from configurations and run folders: ``flux``, ``gains`` and ``plot``."""

from __future__ import annotations

import argparse
from pathlib import Path

from soapy_pwfs.cli.common import load_plan_of, with_config
from soapy_pwfs.errors import ConfigError
from soapy_pwfs.interfaces import preflight


def cmd_flux(args) -> int:
    """Magnitude -> photons per frame per band (table and figure)."""
    from soapy_pwfs.analysis.figures import magnitude_flux_figure

    plan = load_plan_of(args)
    preflight.check_output_dir(Path(args.out))
    for path in magnitude_flux_figure(plan.config, Path(args.out)):
        print(f"wrote {path}")
    return 0


def cmd_gains(args) -> int:
    """Optical gains of KL modes from a run folder."""
    from soapy_pwfs.analysis.optical_gains import run_optical_gains

    bad = [m for m in args.modes if m < 0]
    if bad:
        raise ConfigError("--modes", f"mode indices must be >= 0 (got {bad})")
    run = preflight.check_run_dir(args.run, need_modes=True)  # modal arrays checked too
    out = Path(args.out) if args.out else run
    try:
        preflight.check_output_dir(out, "--out")
    except ConfigError as exc:
        if args.out:
            raise
        raise ConfigError(
            args.run, f"{exc.reason}: the figures go beside the run; give --out FOLDER"
        ) from None
    try:
        paths = run_optical_gains(run, tuple(args.modes), out_dir=out)
    except (ValueError, KeyError) as exc:
        raise ConfigError(args.run, str(exc)) from None
    for path in paths:
        print(f"wrote {path}")
    return 0


def cmd_plot(args) -> int:
    """Compare run folders on one figure."""
    from soapy_pwfs.analysis.figures import compare_runs

    for run in args.runs:
        preflight.check_run_dir(run)
    if args.smooth < 1:
        raise ConfigError("--smooth", f"must be >= 1 frame (got {args.smooth})")
    preflight.check_output_file(Path(args.out), suffixes=(".png", ".pdf", ".svg"))
    path = compare_runs([Path(r) for r in args.runs], Path(args.out), smooth=args.smooth)
    print(f"wrote {path}")
    return 0


def add_flux_command(sub, common: argparse.ArgumentParser) -> None:
    """``soapy_pwfs flux``."""
    p = sub.add_parser(
        "flux", parents=[common], help="magnitude -> photons per frame per band (CSV + PNG)"
    )
    with_config(p)
    p.add_argument("--out", default="runs/flux", help="output folder")
    p.set_defaults(func=cmd_flux)


def add_gains_command(sub, common: argparse.ArgumentParser) -> None:
    """``soapy_pwfs gains``."""
    p = sub.add_parser(
        "gains", parents=[common], help="optical gains of KL modes from a run folder"
    )
    p.add_argument("run", help="run folder written by soapy_pwfs run")
    p.add_argument(
        "--modes",
        type=int,
        nargs="*",
        default=[16, 305],
        help="modes to show as true-vs-measured scatter (the paper: 16 305)",
    )
    p.add_argument(
        "--out",
        metavar="FOLDER",
        help="where optical_gains.csv / .png go (default: the run folder)",
    )
    p.set_defaults(func=cmd_gains)


def add_plot_command(sub, common: argparse.ArgumentParser) -> None:
    """``soapy_pwfs plot``."""
    p = sub.add_parser(
        "plot", parents=[common], help="compare run folders (residual and Strehl vs frame)"
    )
    p.add_argument("runs", nargs="+", help="run folders written by soapy_pwfs run")
    p.add_argument("--out", default="comparison.png", help="PNG file")
    p.add_argument("--smooth", type=int, default=50, help="running mean, frames")
    p.set_defaults(func=cmd_plot)
