"""The numba decorator of the package's kernels, with a cache that cannot stop an import.

numba caches compiled code beside the source (``__pycache__``) or under the user's
home; when neither can be written (a service account without HOME, a read-only
``site-packages``) ``njit(cache=True)`` raises at decoration, so every command would
die at import. Here the cache then moves to a private folder under the system's
temporary directory, and when that cannot be written either, the kernels compile
without a cache; either way one line says so and how to choose (``NUMBA_CACHE_DIR``).
Compiled code is the same with or without a cache: results do not change.
"""

from __future__ import annotations

import logging
import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numba

__all__ = ["compiled"]

log = logging.getLogger(__name__)

_fallback_noted = False


def _private_temporary_cache() -> Path | None:
    """A writable per-user folder for numba's cache under the temporary directory."""
    folder = Path(tempfile.gettempdir()) / f"soapy_pwfs-numba-{os.getuid()}"
    try:
        folder.mkdir(mode=0o700, exist_ok=True)
        with tempfile.TemporaryFile(dir=folder):
            pass
    except OSError:
        return None
    return folder


def _note(text: str) -> None:
    global _fallback_noted
    if not _fallback_noted:
        _fallback_noted = True
        log.warning(text)


def compiled(**options: Any) -> Callable[[Callable], Callable]:
    """Decorator: ``numba.njit(cache=True, nogil=True, **options)``, or its cache-less
    twin where no cache folder can be written (see the module docstring)."""
    options = {"nogil": True, **options}
    return lambda function: _compile(function, options)


def _compile(function: Callable, options: dict[str, Any]) -> Callable:
    try:
        return numba.njit(cache=True, **options)(function)
    except RuntimeError as exc:
        if "cannot cache" not in str(exc):
            raise
    folder = None if numba.config.CACHE_DIR else _private_temporary_cache()
    if folder is not None:
        numba.config.CACHE_DIR = str(folder)
        try:
            kernel = numba.njit(cache=True, **options)(function)
        except RuntimeError:
            numba.config.CACHE_DIR = ""
        else:
            _note(
                f"numba cannot write its cache beside the package or under HOME: compiled "
                f"kernels are cached in {folder} (set NUMBA_CACHE_DIR to choose a folder)"
            )
            return kernel
    _note(
        "numba cannot write a cache anywhere: kernels are compiled at each start "
        "(a few seconds; set NUMBA_CACHE_DIR to a writable folder to keep them)"
    )
    return numba.njit(cache=False, **options)(function)
