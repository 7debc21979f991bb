"""Command line: ``soapy_pwfs run | info | bench | sweep | paper | flux | gains | plot | cache``,
``dispersion``, ``energy-resolution``, ``trade``, ``calibrate``, ``soapy`` and ``examples``.

A configuration argument is a YAML path or the name of a shipped configuration
(``soapy_pwfs examples`` lists them; :mod:`soapy_pwfs.interfaces.shipped` resolves them).

One module per command group (:mod:`~soapy_pwfs.cli.loops`: run, info, calibrate;
:mod:`~soapy_pwfs.cli.campaigns`: sweep, paper; :mod:`~soapy_pwfs.cli.studies`:
energy-resolution, trade, dispersion; :mod:`~soapy_pwfs.cli.figures`: flux, gains, plot;
:mod:`~soapy_pwfs.cli.tools`: cache, soapy, examples; :mod:`~soapy_pwfs.cli.bench`),
each adding its parsers; :mod:`~soapy_pwfs.cli.main` builds the parser from them and
runs a command.

Only this package prints. Every error ends the program with one line on stderr and no
traceback (``--debug`` shows it). Exit status:

- 0: done;
- 1: internal error (a bug: please report it with the ``--debug`` traceback);
- 2: user error (configuration, override, argument, input or output path), found
  before any long computation; the line names the key or path and the fix;
- 3: results could not be written (full disk, ...); nothing partial is left;
- 130 / 143: stopped by Ctrl-C (SIGINT) / SIGTERM; a ``run`` still writes its
  finished frames (flagged ``interrupted``), a sweep keeps its finished points.

The only imports inside functions are the commands' own work (the simulation, its
experiments and figures, matplotlib, dask, Soapy) in each ``cmd_*``: startup time, so
that ``--help`` answers at once and no command pays for what it does not use
(benchmarks/cli_startup.py measures it).
"""

from soapy_pwfs.cli.common import (
    EXIT_INTERNAL,
    EXIT_OK,
    EXIT_OUTPUT,
    EXIT_SIGINT,
    EXIT_SIGTERM,
    EXIT_USAGE,
    Progress,
    UsageError,
    parse_overrides,
)
from soapy_pwfs.cli.main import build_parser, main

__all__ = [
    "EXIT_INTERNAL",
    "EXIT_OK",
    "EXIT_OUTPUT",
    "EXIT_SIGINT",
    "EXIT_SIGTERM",
    "EXIT_USAGE",
    "Progress",
    "UsageError",
    "build_parser",
    "main",
    "parse_overrides",
]
