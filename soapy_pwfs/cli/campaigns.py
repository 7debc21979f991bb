"""Campaigns of closed loops: ``sweep`` and ``paper``."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from soapy_pwfs.cli.common import (
    UsageError,
    add_set_option,
    parse_overrides,
    with_config,
    yaml_value,
)
from soapy_pwfs.errors import ConfigError


def cmd_sweep(args) -> int:
    """Run a parameter sweep with resumable results."""
    from soapy_pwfs.experiments.sweep import run_sweep

    grid = {}
    for item in args.param or []:
        key, sep, values = item.partition("=")
        key = key.strip()
        if not sep or not key or not values.strip():
            raise ConfigError("--param", f"{item!r}: a grid axis looks like KEY=V1,V2,...")
        if key in grid:
            raise ConfigError("--param", f"'{key}' is given twice")
        grid[key] = [yaml_value(key, v, "--param") for v in values.split(",")]
    variants = {}
    for item in args.variant or []:
        name, _, body = item.partition(":")
        if not name.strip() or not body.strip():
            raise ConfigError(
                "--variant", f"{item!r}: a variant looks like NAME:key=value;key=value"
            )
        if name in variants:
            raise ConfigError("--variant", f"'{name}' is given twice")
        variants[name] = parse_overrides([p for p in body.split(";") if p], "--variant")
    table = run_sweep(
        args.config,
        grid,
        seeds=args.seeds,
        out_dir=Path(args.out),
        frames=args.frames,
        variants=variants,
        scheduler=args.scheduler,
        progress=lambda line: print(line, file=sys.stderr),
        overrides=with_precision(parse_overrides(args.set), args.precision),
        store=args.store,
        max_points=args.max_points,
    )
    if not args.no_figures:
        from soapy_pwfs.experiments.sweep_figures import plot_sweep

        for path in plot_sweep(Path(args.out)):
            print(f"figure: {path}", file=sys.stderr)
    print(f"wrote {len(table)} rows to {Path(args.out) / 'results.csv'}")
    return 0


def cmd_paper(args) -> int:
    """Compute the paper's figures from their definitions in conf/paper/ (one or more)."""
    from soapy_pwfs.experiments.paper import run_paper_figure
    from soapy_pwfs.experiments.paper_definition import load_paper_figure

    definitions = list(args.definition)
    variants = [v.strip() for v in args.variants.split(",")] if args.variants else None
    if variants and len(definitions) > 1:
        raise ConfigError("--variants", "names curves of one definition: give only one")
    overrides = with_precision(parse_overrides(args.set), args.precision)
    # Every definition is read before any runs: a typo in the last must not wait hours.
    names = [load_paper_figure(d, args.profile, overrides, variants).name for d in definitions]
    for definition, name in zip(definitions, names, strict=True):
        out = args.out
        if out is not None and len(definitions) > 1:
            out = Path(out) / name  # one folder per figure, one store beside them
        paths = run_paper_figure(
            definition,
            profile=args.profile,
            out=out,
            overrides=overrides,
            scheduler=args.scheduler,
            progress=lambda line: print(line, file=sys.stderr),
            tables_only=args.tables_only,
            store=args.store,
            only_variants=variants,
        )
        for path in paths:
            print(f"wrote {path}")
    return 0


def with_precision(overrides: dict, precision: float | None) -> dict:
    """``--precision E``: every run stops at a long-exposure Strehl error of ``E``
    (``loop.strehl_precision``; its frames are then the most frames)."""
    if precision is None:
        return overrides
    if "loop.strehl_precision" in overrides:
        raise UsageError("--precision", "sets loop.strehl_precision: give it or the --set")
    if not 0 < precision < 1:
        raise UsageError("--precision", f"must be a Strehl error in (0, 1) (got {precision})")
    return {**overrides, "loop.strehl_precision": precision}


def add_precision_option(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--precision",
        type=float,
        metavar="E",
        help="stop each run once its long-exposure Strehl's standard error is <= E "
        "(loop.strehl_precision, docs/precision.md); the frames become the most frames",
    )


def add_sweep_command(sub, common: argparse.ArgumentParser) -> None:
    """``soapy_pwfs sweep``."""
    p = sub.add_parser("sweep", parents=[common], help="run a grid of closed loops, resumable")
    with_config(p)
    p.add_argument(
        "--param",
        action="append",
        metavar="KEY=V1,V2,...",
        help="grid axis, e.g. --param photometry.magnitude=8,10,12",
    )
    p.add_argument(
        "--variant",
        action="append",
        metavar="NAME:KEY=V;KEY=V",
        help="a named set of overrides, e.g. 'single-500:control.scheme=single;"
        "control.band=0' (repeat for several)",
    )
    p.add_argument("--seeds", type=int, default=4, help="atmospheres per grid point")
    p.add_argument(
        "--max-points",
        type=int,
        help="refuse a grid of more points than this (default 100000)",
    )
    p.add_argument("--no-figures", action="store_true", help="skip the sweep figure")
    p.add_argument("--frames", type=int, help="frames per run")
    p.add_argument("--out", required=True, help="sweep folder (resumed if it exists)")
    p.add_argument(
        "--scheduler",
        default="serial",
        help="serial, processes, or a Dask scheduler address (tcp://host:8786)",
    )
    p.add_argument(
        "--store",
        help="folder of finished runs shared between sweeps: a run with the same resolved "
        "configuration is taken from it instead of run again",
    )
    add_precision_option(p)
    p.set_defaults(func=cmd_sweep)


def add_paper_command(sub, common: argparse.ArgumentParser) -> None:
    """``soapy_pwfs paper``."""
    p = sub.add_parser(
        "paper", parents=[common], help="compute a paper figure from conf/paper/<figure>.yaml"
    )
    p.add_argument(
        "definition",
        nargs="+",
        help="paper definition(s), e.g. conf/paper/fig3_strehl_vs_magnitude.yaml (or the "
        "shipped name paper/fig3_strehl_vs_magnitude), or "
        "conf/paper/*.yaml for every figure (with --out: one folder per figure in it)",
    )
    p.add_argument(
        "--profile", default="quick", help="quick (minutes) or full (the paper's statistics)"
    )
    add_set_option(p, "override a configuration key for every run of the figure")
    p.add_argument("--out", help="output folder (default runs/paper/NAME); resumed if it exists")
    p.add_argument(
        "--scheduler", default="serial", help="sweeps: serial, processes or a Dask address"
    )
    p.add_argument(
        "--tables-only",
        action="store_true",
        help="sweeps: table and figure of the finished runs so far, running nothing",
    )
    p.add_argument(
        "--store",
        help="folder of finished runs shared between the figures (default: store/ beside "
        "the figure's folder, runs/paper/store)",
    )
    p.add_argument(
        "--variants",
        metavar="A,B,...",
        help="sweeps: only these curves of the profile (e.g. to split a campaign between "
        "processes or machines that share the store, each with its own --out; then "
        "--tables-only tabulates every curve from the store)",
    )
    add_precision_option(p)
    p.set_defaults(func=cmd_paper)
