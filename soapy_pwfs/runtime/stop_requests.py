"""Stop requests: a Ctrl-C or a batch system's SIGTERM, noted, then honoured at a safe point.

The command line's signal handler raises ``KeyboardInterrupt`` at once, which stops
most of the work where it is. But Python drops an exception raised inside a callback
that C code calls back into (numba's compiler cache notifies llvmlite through ctypes
while a kernel is compiled; a ``__del__``; a weakref callback): it prints "Exception
ignored" and goes on, and the run then went on for its whole length (measured: about
1 SIGTERM in 25 during set-up with a warm cache). So the handler also notes the
signal here, and the loop asks at every frame (:func:`honour`), which no callback can
swallow.

Only the main thread is stopped this way: a worker thread that asks goes on, and the
main thread ends it the way it ends any side work.
"""

from __future__ import annotations

import threading

_noted: list[int] = []


def note(signum: int) -> None:
    """Record that signal ``signum`` asked the process to stop."""
    _noted.append(int(signum))


def clear() -> None:
    """Forget every request (a new command starts)."""
    _noted.clear()


def noted() -> tuple[int, ...]:
    """The signals noted since the last :func:`clear`, first first."""
    return tuple(_noted)


def pending() -> bool:
    """Whether a stop was asked for."""
    return bool(_noted)


def honour() -> None:
    """Raise ``KeyboardInterrupt`` in the main thread when a stop was asked for.

    Raises
    ------
    KeyboardInterrupt
        When :func:`note` was called since the last :func:`clear`, and this is the
        main thread.
    """
    if _noted and threading.current_thread() is threading.main_thread():
        raise KeyboardInterrupt
