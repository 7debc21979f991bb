"""Running a sweep's points: serially, on a local process pool, or on Dask.

The serial scheduler claims each point in a shared store before running it and
defers the points another process is computing (:mod:`.store_claims`); the
``processes`` pool's workers end when the sweep that started them dies, even by
SIGKILL; Dask runs on a local cluster or at a scheduler address, checked before any
point runs (:func:`check_sweep_scheduler`). Each hands every finished row to the sweep's
``finished`` callback, in the order the points finish.
"""

from __future__ import annotations

import contextlib
import os
import signal
import threading
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

from soapy_pwfs.experiments.store_claims import CLAIMS_FOLDER, process_alive, release
from soapy_pwfs.experiments.sweep_point import run_point
from soapy_pwfs.runtime.scheduler_check import DASK_CONNECT_TIMEOUT_S, check_scheduler

__all__ = ["CLAIM_POLL_S", "DASK_CONNECT_TIMEOUT_S", "check_scheduler"]

#: The name this module had for :func:`soapy_pwfs.runtime.scheduler_check.check_scheduler`.
check_sweep_scheduler = check_scheduler

Report = Callable[[str], None]


def _worker_init(sweep_pid: int) -> None:
    """Make a pool worker end when the sweep that started it dies (even by SIGKILL)."""
    with contextlib.suppress(OSError, AttributeError):
        import ctypes

        # Linux: the kernel kills this worker when its parent dies (PR_SET_PDEATHSIG).
        # The parent is the sweep (fork) or its fork server, which ends with the sweep.
        ctypes.CDLL(None, use_errno=True).prctl(1, int(signal.SIGKILL))
    parent = os.getppid()
    if not process_alive(sweep_pid):  # the sweep died before prctl took effect
        os._exit(1)
    threading.Thread(target=_watch_parent, args=(sweep_pid, parent), daemon=True).start()


def _watch_parent(sweep_pid: int, parent: int, period_s: float = 0.5) -> None:
    """Portable fallback of PR_SET_PDEATHSIG: exit when reparented or the sweep is gone."""
    while os.getppid() == parent and process_alive(sweep_pid):
        time.sleep(period_s)
    os._exit(1)  # the point in progress is unwritten (writes are atomic renames)


def _stop_pool(pool) -> None:
    """Cancel queued points and end the running workers (they record nothing)."""
    # Taken before shutdown(), which forgets them.
    processes = list((getattr(pool, "_processes", None) or {}).values())
    pool.shutdown(wait=False, cancel_futures=True)
    for process in processes:
        with contextlib.suppress(OSError, ValueError):
            process.terminate()
    for process in processes:
        with contextlib.suppress(OSError, ValueError, AssertionError):
            process.join(timeout=5)
            if process.is_alive():
                process.kill()


#: How often a serial sweep looks for runs that other processes are computing (s).
CLAIM_POLL_S = 5.0


def run_serial(
    base, todo, frames, out_dir, finished, made_meanwhile, claim, report: Report
) -> None:
    """Run ``todo`` in order; points claimed by another process go last, and are taken
    from the store once it has them (or run here if their claim goes stale)."""
    pending = list(todo)
    waiting_for = 0  # reported once per change, not at every poll
    while pending:
        deferred = []
        for point in pending:
            row = made_meanwhile(point)
            if row is not None:
                finished(row, stored=True)
                continue
            held = claim(point)
            if held is False:
                deferred.append(point)
                continue
            try:
                # stored between the look above and the claim: take it
                row = made_meanwhile(point)
                if row is not None:
                    finished(row, stored=True)
                else:
                    finished(run_point(base, point, frames, out_dir))
            finally:
                release(held if isinstance(held, Path) else None)
        if len(deferred) == len(pending):
            if len(deferred) != waiting_for:
                report(
                    f"sweep: waiting for {len(deferred)} run(s) that another process is "
                    f"computing (claims in {CLAIMS_FOLDER}/ of the store)"
                )
                waiting_for = len(deferred)
            time.sleep(CLAIM_POLL_S)
        pending = deferred


def run_processes(scheduler, base, todo, frames, out_dir, finished) -> None:
    pool = ProcessPoolExecutor(
        max_workers=max(1, (os.cpu_count() or 2) // 2),
        initializer=_worker_init,
        initargs=(os.getpid(),),
    )
    try:
        futures = [pool.submit(run_point, base, p, frames, out_dir) for p in todo]
        for future in as_completed(futures):
            finished(future.result())
    except BaseException:
        _stop_pool(pool)
        raise
    pool.shutdown(wait=True)


def run_dask(scheduler, base, todo, frames, out_dir, finished) -> None:
    # dask is imported only here: serial and process sweeps never pay its start-up.
    from dask.distributed import Client, LocalCluster
    from dask.distributed import as_completed as dask_as_completed

    cluster = LocalCluster(n_workers=1, threads_per_worker=1) if scheduler == "dask" else None
    try:
        with Client(cluster if cluster is not None else scheduler) as client:
            futures = [client.submit(run_point, base, p, frames, out_dir, pure=False) for p in todo]
            try:
                for future in dask_as_completed(futures):
                    finished(future.result())
            except BaseException:
                client.cancel(futures)  # interrupted: no worker goes on computing
                raise
    finally:
        if cluster is not None:
            cluster.close()
