"""The parser, built from the command modules, and the entry point."""

from __future__ import annotations

import argparse
import logging
import os
import signal
import sys
import threading
import traceback

from soapy_pwfs._version import __version__
from soapy_pwfs.cli.bench import add_bench_command
from soapy_pwfs.cli.campaigns import add_paper_command, add_sweep_command
from soapy_pwfs.cli.common import (
    EXIT_INTERNAL,
    EXIT_OK,
    EXIT_OUTPUT,
    EXIT_USAGE,
    Parser,
    interrupted_status,
    one_line,
)
from soapy_pwfs.cli.figures import add_flux_command, add_gains_command, add_plot_command
from soapy_pwfs.cli.loops import add_calibrate_command, add_info_command, add_run_command
from soapy_pwfs.cli.paths import leave_a_deleted_current_folder, resolve_shipped_names
from soapy_pwfs.cli.streams import PipeSafe, open_standard_streams
from soapy_pwfs.cli.studies import (
    add_dispersion_command,
    add_energy_resolution_command,
    add_trade_command,
)
from soapy_pwfs.cli.tools import add_cache_command, add_examples_command, add_soapy_command
from soapy_pwfs.errors import ConfigError, OutputError, ParameterError
from soapy_pwfs.runtime import stop_requests


def build_parser() -> argparse.ArgumentParser:
    """The argument parser (also used by the docs)."""
    parser = Parser(
        prog="soapy_pwfs",
        description="Polychromatic pyramid WFS with an MKID detector in a closed AO loop. "
        "Exit status: 0 done, 1 internal error, 2 user error, 3 results not written, "
        "130/143 stopped by SIGINT/SIGTERM.",
    )
    parser.add_argument("--debug", action="store_true", help="show the traceback of an error")
    parser.add_argument("--version", action="version", version=f"soapy_pwfs {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=Parser)
    # --debug is accepted after the command too (default SUPPRESS keeps the top one).
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument(
        "--debug",
        action="store_true",
        default=argparse.SUPPRESS,
        help="show the traceback of an error",
    )
    add_run_command(sub, common)
    add_info_command(sub, common)
    add_bench_command(sub, common)
    add_sweep_command(sub, common)
    add_paper_command(sub, common)
    add_flux_command(sub, common)
    add_gains_command(sub, common)
    add_plot_command(sub, common)
    add_dispersion_command(sub, common)
    add_energy_resolution_command(sub, common)
    add_trade_command(sub, common)
    add_calibrate_command(sub, common)
    add_cache_command(sub, common)
    add_soapy_command(sub, common)
    add_examples_command(sub, common)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``soapy_pwfs`` console script; returns the exit status."""

    open_standard_streams()  # before logging takes hold of sys.stderr
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    argv = list(sys.argv[1:] if argv is None else argv)
    debug = "--debug" in argv or os.environ.get("SOAPY_PWFS_DEBUG", "") not in ("", "0")

    def _stop(signum, frame):  # a batch system's SIGTERM stops like Ctrl-C
        stop_requests.note(signum)  # honoured by the loop if a callback drops the raise
        raise KeyboardInterrupt

    stop_requests.clear()
    streams = sys.stdout, sys.stderr
    sys.stdout, sys.stderr = PipeSafe(sys.stdout), PipeSafe(sys.stderr)
    previous = {}
    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGINT, signal.SIGTERM):
            previous[sig] = signal.signal(sig, _stop)
    try:
        parser = build_parser()
        try:
            args = parser.parse_args(argv)
        except SystemExit as exc:  # --help
            return int(exc.code or 0)
        resolve_shipped_names(args)
        leave_a_deleted_current_folder(args)
        status = int(args.func(args) or 0)
        sys.stdout.flush()
        if sys.stdout.failure is not None and status == EXIT_OK:
            reason = sys.stdout.failure.strerror or type(sys.stdout.failure).__name__
            print(
                f"soapy_pwfs: output error: standard output could not be written ({reason}); "
                "the command's files were written",
                file=sys.stderr,
            )
            return EXIT_OUTPUT
        return status
    except (ConfigError, ParameterError) as exc:
        if debug:
            raise
        print(f"soapy_pwfs: error: {one_line(exc)}", file=sys.stderr)
        return EXIT_USAGE
    except OutputError as exc:
        if debug:
            raise
        print(f"soapy_pwfs: output error: {one_line(exc)}", file=sys.stderr)
        return EXIT_OUTPUT
    except BrokenPipeError:
        # The reader of stdout stopped reading (soapy_pwfs examples | head): what it took
        # was written; point stdout at /dev/null so the exit-time flush cannot raise again.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return EXIT_OK
    except KeyboardInterrupt:
        if debug:
            traceback.print_exc()
        print("soapy_pwfs: interrupted", file=sys.stderr)
        return interrupted_status()
    except Exception as exc:
        if debug:
            raise
        print(
            f"soapy_pwfs: internal error: {type(exc).__name__}: {one_line(exc)} "
            "(rerun with --debug for the traceback and please report it)",
            file=sys.stderr,
        )
        return EXIT_INTERNAL
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        stop_requests.clear()  # a later loop in this process (tests, notebooks) must run
        for stream in (sys.stdout, sys.stderr):  # a reader gone now must not fail the exit
            stream.flush()
        sys.stdout, sys.stderr = streams
