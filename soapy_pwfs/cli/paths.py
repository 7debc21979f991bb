"""Configuration arguments that are shipped names, and a current folder that was deleted."""

from __future__ import annotations

import os

from soapy_pwfs.cli.common import UsageError
from soapy_pwfs.interfaces.shipped import resolve_config_argument


def resolve_shipped_names(args) -> None:
    """A configuration argument may be a shipped name instead of a path."""
    if isinstance(getattr(args, "config", None), str):
        args.config = resolve_config_argument(args.config)
    if args.command == "paper":
        args.definition = [resolve_config_argument(d) for d in args.definition]
    if args.command in ("energy-resolution", "trade"):
        args.study = resolve_config_argument(args.study)


#: Arguments that name files or folders, and the commands whose output folder defaults
#: to a relative one (``runs/...``) when ``--out`` is not given.
_PATH_ARGUMENTS = ("config", "definition", "study", "run", "runs", "out")


_RELATIVE_DEFAULT_OUT = ("run", "paper")


def leave_a_deleted_current_folder(args) -> None:
    """Run from ``/`` when the current folder was deleted, or refuse a relative path.

    A shell can sit in a folder that another process removed. Nothing relative can be
    read or written there, and numba (compiling the kernels) resolves source paths
    against it and fails. Absolute paths (and shipped names, resolved to the installed
    files) need no current folder, so the command goes on from ``/``; a relative path
    is refused naming its argument before any work.
    """
    try:
        os.getcwd()
        return
    except FileNotFoundError:
        pass
    for dest in _PATH_ARGUMENTS:
        value = getattr(args, dest, None)
        if value is None and dest == "out" and args.command in _RELATIVE_DEFAULT_OUT:
            value = "runs/"  # the default output folder is relative to the current one
        for path in value if isinstance(value, list) else [value]:
            if isinstance(path, (str, os.PathLike)) and not os.path.isabs(path):
                option = f"--{dest}" if dest == "out" else dest
                raise UsageError(
                    option,
                    f"the current folder no longer exists (removed while the shell was in "
                    f"it), so the relative path {str(path)!r} cannot be used: cd to a folder "
                    "that exists, or give the path in full",
                )
    os.chdir(os.sep)
