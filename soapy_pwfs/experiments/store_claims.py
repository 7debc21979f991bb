"""Claims on the runs of a shared store, so that sweeps sharing it never run one twice.

A serial sweep with a store (``run_sweep(store=...)``) claims a run before computing
it: it creates ``<store>/claims/<fingerprint>.claim`` exclusively (``O_EXCL``), holding
its host, pid and start time, and removes it once the run is stored (or the run fails
or is stopped). A run claimed by another live process is deferred: the sweep goes on
with its other runs and takes the deferred ones from the store when their owner has
stored them. A claim is stale, and is taken over, when its process is gone (same host)
or when it is older than :data:`CLAIM_MAX_AGE_S` (another host, whose processes cannot
be seen from here). A claim file that cannot be read is live while it is younger than
:data:`TORN_CLAIM_GRACE_S` (its owner may be writing it) and stale after.
"""

from __future__ import annotations

import contextlib
import json
import os
import socket
import time
from pathlib import Path

#: A claim from another host is honoured this long (s); the longest run of the paper
#: campaign takes ~2 min on the 2-core VM.
CLAIM_MAX_AGE_S = 6 * 3600.0

#: How long a claim file that cannot be read yet is taken as being written (s).
TORN_CLAIM_GRACE_S = 60.0

CLAIMS_FOLDER = "claims"


def claim_path(store: Path, fingerprint: str) -> Path:
    """The claim file of run ``fingerprint`` in ``store``."""
    return Path(store) / CLAIMS_FOLDER / f"{fingerprint}.claim"


def process_alive(pid: int) -> bool:
    """True when process ``pid`` exists on this host."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's process: it exists
        return True
    return True


def claim_is_live(path: Path, now: float | None = None) -> bool:
    """True when the claim at ``path`` belongs to a process that may still be running."""
    try:
        claim = json.loads(path.read_text())
        host, pid, started = str(claim["host"]), int(claim["pid"]), float(claim["started"])
    except FileNotFoundError:
        return False
    except (OSError, UnicodeDecodeError, ValueError, KeyError, TypeError):
        # created but not yet written, or damaged: live only while it may be the former
        try:
            age = (time.time() if now is None else now) - path.stat().st_mtime
        except FileNotFoundError:
            return False
        return age < TORN_CLAIM_GRACE_S
    if host == socket.gethostname():
        return pid != os.getpid() and process_alive(pid)
    return (time.time() if now is None else now) - started < CLAIM_MAX_AGE_S


def try_claim(store: Path, fingerprint: str) -> Path | None:
    """Claim run ``fingerprint``; the claim's path, or None when another process holds it.

    A stale claim (see :func:`claim_is_live`) is removed and claimed afresh.
    """
    path = claim_path(store, fingerprint)
    path.parent.mkdir(parents=True, exist_ok=True)
    record = json.dumps({"host": socket.gethostname(), "pid": os.getpid(), "started": time.time()})
    for _ in range(2):
        try:
            fd = os.open(path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
        except FileExistsError:
            if claim_is_live(path):
                return None
            with contextlib.suppress(FileNotFoundError):
                path.unlink()  # stale: its owner is gone
            continue
        with os.fdopen(fd, "w") as out:
            out.write(record)
        return path
    return None  # another process took the stale claim over first


def release(path: Path | None) -> None:
    """Remove a claim made by :func:`try_claim` (nothing for None)."""
    if path is not None:
        with contextlib.suppress(FileNotFoundError):
            path.unlink()
