"""The ``--scheduler`` of a sweep or a calibration, checked before any work starts."""

from __future__ import annotations

import re

from soapy_pwfs.errors import ConfigError

#: How long a sweep waits for a Dask scheduler address to answer (s).
DASK_CONNECT_TIMEOUT_S = 5.0


def check_reachable(address: str, timeout_s: float = DASK_CONNECT_TIMEOUT_S) -> None:
    """A ``tcp://``/``tls://`` Dask address must accept a connection, before any point."""
    import socket

    protocol, _, rest = address.partition("://")
    if protocol not in ("tcp", "tls"):
        return  # other transports (ucx, inproc, ws) are left to Dask
    host, colon, port = rest.rstrip("/").rpartition(":")
    if not colon or not port.isdigit() or not host:
        raise ConfigError("--scheduler", f"{address!r}: a Dask address looks like tcp://host:8786")
    try:
        with socket.create_connection((host.strip("[]"), int(port)), timeout=timeout_s):
            pass
    except (OSError, OverflowError, ValueError) as exc:
        why = getattr(exc, "strerror", None) or str(exc) or type(exc).__name__
        raise ConfigError(
            "--scheduler",
            f"cannot reach the Dask scheduler at {address} ({why}): start it "
            "('dask scheduler' on that host) or check the address",
        ) from None


def check_scheduler(scheduler: str) -> None:
    """Refuse an unknown scheduler, a missing Dask, or an address that does not answer."""
    if scheduler in ("serial", "processes"):
        return
    if scheduler != "dask" and not re.fullmatch(r"[a-z]+://\S+", scheduler):
        raise ConfigError(
            "--scheduler",
            f"unknown scheduler {scheduler!r}: use serial, processes, dask, or a Dask "
            "scheduler address such as tcp://host:8786",
        )
    try:
        import dask.distributed  # noqa: F401
    except ImportError:
        raise ConfigError(
            "--scheduler",
            f"{scheduler!r} needs dask[distributed]: pip install -e '.[dask]' "
            "(or use --scheduler processes)",
        ) from None
    if scheduler != "dask":
        check_reachable(scheduler)
