"""The cache, Soapy and the shipped configurations: ``cache``, ``soapy``, ``examples``."""

from __future__ import annotations

import argparse
import contextlib
import sys
from pathlib import Path

from soapy_pwfs.cli.common import EXIT_OK, UsageError, add_set_option, parse_overrides
from soapy_pwfs.config.loader import read_config_mapping
from soapy_pwfs.errors import ConfigError
from soapy_pwfs.interfaces import shipped
from soapy_pwfs.runtime.cache import cache_entries, clear_cache, default_cache_dir


def cmd_cache(args) -> int:
    """Show or clear the set-up cache (only the files soapy_pwfs wrote are touched)."""
    root = default_cache_dir()
    if root.exists() and not root.is_dir():
        raise ConfigError(
            "SOAPY_PWFS_CACHE", f"{root} is a file, not a folder; point it at a folder"
        )
    ours, foreign = cache_entries(root)
    size = 0
    for path in ours:
        with contextlib.suppress(OSError):  # removed meanwhile by another process
            size += path.stat().st_size
    other = f"; {len(foreign)} other entries, not soapy_pwfs's" if foreign else ""
    print(f"cache: {root} ({len(ours)} files, {size / 2**20:.1f} MiB{other})")
    if args.clear and root.exists():
        try:
            removed, freed, kept = clear_cache(root)
        except ValueError as exc:
            raise ConfigError("SOAPY_PWFS_CACHE", str(exc)) from None
        kept_text = f"; kept {len(kept)} entries soapy_pwfs did not write" if kept else ""
        print(f"cleared: removed {removed} files ({freed / 2**20:.1f} MiB){kept_text}")
    return 0


def cmd_soapy(args) -> int:
    """Run a plain Soapy YAML whose WFS is ours (needs soapy, see docs/soapy.md)."""
    read_config_mapping(args.config)  # a missing or unreadable file is a user error
    if args.frames is not None and args.frames < 1:
        raise ConfigError("--frames", f"must be >= 1 loop frame (got {args.frames})")
    try:
        from soapy_pwfs import soapy_plugin
    except ImportError as exc:
        print(f"soapy_pwfs: {exc}", file=sys.stderr)
        return 2
    overrides = parse_overrides(args.set)
    if args.frames is not None:
        overrides["nIters"] = args.frames
    try:
        sim, result = soapy_plugin.run_soapy(args.config, overrides, args.verbosity)
    except soapy_plugin.confParse.ConfigurationError as exc:  # Soapy's own config errors
        if isinstance(exc, ConfigError):
            raise
        print(f"soapy_pwfs: Soapy configuration error: {exc}", file=sys.stderr)
        return 2
    print(f"Soapy {soapy_plugin.soapy.__version__}, WFS: {', '.join(result.wfs_types)}")
    for i, strehl in enumerate(result.long_strehl):
        wavelength_nm = float(sim.config.scis[i].wavelength) * 1e9
        print(
            f"science camera {i}: long-exposure Strehl at {wavelength_nm:.0f} nm "
            f"after {result.frames} frames: {strehl:.3f}"
        )
    print(f"set-up {result.setup_s:.1f} s, loop {result.seconds_per_frame * 1e3:.1f} ms/frame")
    return 0


def cmd_examples(args) -> int:
    """List the shipped configurations, print one, or copy one (or all) into a folder."""
    if args.all and args.name:
        raise UsageError("--all", "copies every configuration: give no NAME with it")
    if args.name is None and not args.all:
        if args.out is not None:
            raise UsageError("--out", "give the NAME of the configuration to copy (or --all)")
        configs = shipped.shipped_configs()
        width = max(len(c.name) for c in configs)
        print(
            "Shipped configurations: 'soapy_pwfs COMMAND NAME' runs one, "
            "'soapy_pwfs examples NAME --out DIR' copies it to edit."
        )
        print(f"  {'NAME':<{width}}  {'COMMAND':<10}  DESCRIPTION")
        for c in configs:
            print(f"  {c.name:<{width}}  {c.command:<10}  {c.description}")
        return EXIT_OK
    if args.out is None:
        if args.all:
            raise UsageError("--all", "needs --out DIR")
        print(shipped.get_shipped(args.name).path.read_text(encoding="utf-8"), end="")
        return EXIT_OK
    out = Path(args.out)
    written = shipped.copy_all_shipped(out) if args.all else shipped.copy_shipped(args.name, out)
    for path in written:
        print(f"wrote {path}")
    return EXIT_OK


def add_cache_command(sub, common: argparse.ArgumentParser) -> None:
    """``soapy_pwfs cache``."""
    p = sub.add_parser("cache", parents=[common], help="show or clear the set-up cache")
    p.add_argument(
        "--clear",
        action="store_true",
        help="remove the package's own entries (interaction matrices, KL bases, FFTW "
        "wisdom); other files in the folder are kept and listed",
    )
    p.set_defaults(func=cmd_cache)


def add_soapy_command(sub, common: argparse.ArgumentParser) -> None:
    """``soapy_pwfs soapy``."""
    p = sub.add_parser(
        "soapy", parents=[common], help="run a Soapy YAML with our WFS plugged in (needs soapy)"
    )
    p.add_argument("config", help="Soapy YAML, or the shipped name soapy/mkid_pwfs")
    add_set_option(p, "override a Soapy key, e.g. --set WFS.0.scheme=summed --set nIters=100")
    p.add_argument("--frames", type=int, help="loop frames (Soapy's nIters)")
    p.add_argument("--verbosity", type=int, help="Soapy's logging level (0 silent)")
    p.set_defaults(func=cmd_soapy)


def add_examples_command(sub, common: argparse.ArgumentParser) -> None:
    """``soapy_pwfs examples``."""
    p = sub.add_parser(
        "examples",
        parents=[common],
        help="list the shipped configurations, print one, or copy one to edit",
    )
    p.add_argument("name", nargs="?", help="a shipped name (without it: the list)")
    p.add_argument(
        "--out",
        help="copy NAME into this folder (with the paper definitions built on it and its "
        "Soapy YAML; conf/'s layout; existing files are never overwritten)",
    )
    p.add_argument("--all", action="store_true", help="with --out: copy every configuration")
    p.set_defaults(func=cmd_examples)
