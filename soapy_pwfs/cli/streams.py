"""Standard streams that survive a closed pipe, a full disk or a closed descriptor."""

from __future__ import annotations

import io
import os
import sys


class PipeSafe:
    """A text stream whose reader may go away or whose file may fill up.

    A closed pipe (``soapy_pwfs run ... | head``) must not turn a finished, saved run
    into a failure: on the first BrokenPipeError the file descriptor is pointed at
    /dev/null (so neither a later write nor the flush at exit fails) and the command goes
    on to its own exit status. Any other write error (``> /dev/full``, an I/O error) is
    kept in :attr:`failure` and later text is dropped: :func:`main` reports it in one
    line as an output error once the command's own work is done. Installed on stdout and
    stderr for the time of :func:`main`.
    """

    def __init__(self, stream) -> None:
        self._stream = stream
        self._gone = False
        self.failure: OSError | None = None

    def write(self, text: str) -> int:
        if not self._gone:
            try:
                return self._stream.write(text)
            except BrokenPipeError:
                self._reader_gone()
            except OSError as exc:
                self._failed(exc)
        return len(text)

    def flush(self) -> None:
        if not self._gone:
            try:
                self._stream.flush()
            except BrokenPipeError:
                self._reader_gone()
            except OSError as exc:
                self._failed(exc)

    def _failed(self, exc: OSError) -> None:
        self.failure = self.failure or exc
        self._reader_gone()

    def _reader_gone(self) -> None:
        self._gone = True
        try:
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, self._stream.fileno())
            os.close(devnull)
        except (OSError, ValueError, AttributeError):
            pass  # not a file descriptor (a test's capture): dropping the text is enough

    def __getattr__(self, name: str):
        return getattr(self._stream, name)


def open_standard_streams() -> None:
    """Give a closed standard descriptor (``>&-``, ``2>&-``) /dev/null.

    With descriptor 1 or 2 closed, Python sets ``sys.stdout`` / ``sys.stderr`` to None
    (every print fails), and the next file the command opens would *become* descriptor
    1 or 2, so that a stray write would land in a result file. Reopening them on
    /dev/null first closes both holes; the command's files and exit status say the rest.
    """
    import os

    for fd, name in ((0, "stdin"), (1, "stdout"), (2, "stderr")):
        try:
            os.fstat(fd)
            if getattr(sys, name) is not None:
                continue
        except OSError:
            devnull = os.open(os.devnull, os.O_RDONLY if fd == 0 else os.O_WRONLY)
            if devnull != fd:
                os.dup2(devnull, fd)
                os.close(devnull)
        mode = "r" if fd == 0 else "w"
        setattr(sys, name, io.TextIOWrapper(io.FileIO(fd, mode, closefd=False), write_through=True))
