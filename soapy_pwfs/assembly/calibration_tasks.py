"""The interaction matrix measured as independent chunks, on a scheduler
(``soapy_pwfs calibrate``).

A calibration is ``2 x modes`` noiseless sensor frames: hours for an ELT-class sensor
on one machine. Its chunks (:func:`soapy_pwfs.assembly.build.calibration_chunks`) are
independent: each task rebuilds the sensor and the mirror from the configuration (the
mirror's basis from the worker's own cache, made once per machine) and measures its
columns; the client stores every chunk in its cache as it arrives (an interrupted
calibration keeps what was finished), then the whole matrix, which ``soapy_pwfs run``
reads.
"""

from __future__ import annotations

import json
import multiprocessing
import os
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import asdict
from pathlib import Path

import numpy as np

from soapy_pwfs.assembly.build import (
    build_detector,
    build_dm,
    build_optics,
    build_sensor,
    calibrate,
    calibration_chunks,
    calibration_inputs,
    calibration_part_inputs,
)
from soapy_pwfs.assembly.plan import resolve
from soapy_pwfs.config.schema import SimulationConfig
from soapy_pwfs.runtime.cache import DiskCache, hash_inputs

Report = Callable[[str], None]


def calibration_task(
    config_data: dict, lo: int, hi: int, cache_dir: str | None = None
) -> tuple[int, int, np.ndarray]:
    """On a worker: columns ``lo:hi`` of a configuration's interaction matrix.

    ``config_data`` is ``dataclasses.asdict`` of the configuration (plain data, so any
    scheduler can ship it); ``cache_dir`` the worker's cache (default: its own).
    """
    from soapy_pwfs.config.loader import config_from_dict

    plan = resolve(config_from_dict(config_data))
    config = plan.config
    cache = DiskCache(Path(cache_dir) if cache_dir else None, config.numerics.cache)
    pupil, optics = build_optics(plan)
    sensor = build_sensor(plan, optics, build_detector(plan))
    dm = build_dm(config, pupil, cache)
    columns = sensor.interaction_matrix(
        dm.opd_nm, dm.n_modes, config.control.pushpull_nm, modes=(lo, hi)
    )
    return lo, hi, columns


def missing_chunks(config: SimulationConfig, cache: DiskCache) -> list[tuple[int, int]]:
    """The chunks of the configuration's calibration its cache holds neither whole nor
    as parts."""
    inputs = calibration_inputs(resolve(config))
    if cache.path("interaction", hash_inputs(inputs)).exists():
        return []
    return [
        (lo, hi)
        for lo, hi in calibration_chunks(config.dm.n_modes)
        if not cache.path(
            "interaction_part", hash_inputs(calibration_part_inputs(inputs, lo, hi))
        ).exists()
    ]


def spread_calibration(
    config: SimulationConfig,
    scheduler: str = "serial",
    cache_dir: Path | None = None,
    report: Report | None = None,
) -> np.ndarray:
    """Measure the missing chunks on ``scheduler``, store them, assemble the matrix.

    Parameters
    ----------
    config : SimulationConfig
    scheduler : str
        ``serial`` (here), ``processes`` (a local pool, half the cores), ``dask`` (a
        local Dask cluster) or a Dask scheduler address (``tcp://host:8786``).
    cache_dir : pathlib.Path, optional
        The client's cache (default :func:`soapy_pwfs.runtime.cache.default_cache_dir`); local
        workers share it, remote ones use their own for the mirror's basis.
    report : callable, optional
        Called with a line per stored chunk.

    Returns
    -------
    numpy.ndarray
        The interaction matrix, as ``soapy_pwfs run`` will read it from the cache.
    """
    report = report or (lambda line: None)
    plan = resolve(config)
    cache = DiskCache(cache_dir, config.numerics.cache)
    inputs = calibration_inputs(plan)
    todo = missing_chunks(config, cache)
    total = len(calibration_chunks(config.dm.n_modes))
    report(f"calibration: {total} chunks of modes, {len(todo)} to measure ({scheduler})")
    data = json.loads(json.dumps(asdict(config), default=list))
    worker_cache = str(cache.root) if scheduler in ("serial", "processes", "dask") else None

    def store(lo: int, hi: int, columns: np.ndarray) -> None:
        part = calibration_part_inputs(inputs, lo, hi)
        cache.save("interaction_part", hash_inputs(part), inputs=part, columns=columns)
        report(f"  modes {lo}-{hi - 1} stored")

    if todo:
        _run_tasks(scheduler, data, todo, worker_cache, store)
    pupil, optics = build_optics(plan)
    sensor = build_sensor(plan, optics, build_detector(plan))
    return calibrate(plan, sensor, build_dm(config, pupil, cache), cache)


def _stop_workers(pool: ProcessPoolExecutor) -> None:
    """Terminate a process pool's workers now and drop its queued tasks."""
    # no public way to end running tasks before Python 3.14's terminate_workers()
    processes = list((getattr(pool, "_processes", None) or {}).values())
    for process in processes:
        process.terminate()
    for process in processes:
        process.join(timeout=5)
    for process in processes:  # still starting up, or deaf to SIGTERM: SIGKILL
        if process.is_alive():
            process.kill()
            process.join(timeout=5)
    pool.shutdown(wait=False, cancel_futures=True)


def _run_tasks(scheduler, data, todo, worker_cache, store) -> None:
    if scheduler == "serial":
        for lo, hi in todo:
            store(*calibration_task(data, lo, hi, worker_cache))
        return
    if scheduler == "processes":
        # spawned, not forked: the client holds FFTW and BLAS threads, and a fork of a
        # threaded process can inherit a held lock (the worker then never starts)
        pool = ProcessPoolExecutor(
            max_workers=max(1, (os.cpu_count() or 2) // 2),
            mp_context=multiprocessing.get_context("spawn"),
        )
        try:
            futures = [pool.submit(calibration_task, data, lo, hi, worker_cache) for lo, hi in todo]
            for future in as_completed(futures):
                store(*future.result())
        except BaseException:
            # Stopped (Ctrl-C, SIGTERM) or failed: a pool's exit would wait for the chunks
            # its workers are computing; they are stopped instead (their finished chunks
            # are stored already, so a rerun resumes from them).
            _stop_workers(pool)
            raise
        pool.shutdown()
        return
    from dask.distributed import Client, LocalCluster
    from dask.distributed import as_completed as dask_as_completed

    from soapy_pwfs.runtime.scheduler_check import check_scheduler

    check_scheduler(scheduler)
    cluster = LocalCluster(n_workers=1, threads_per_worker=1) if scheduler == "dask" else None
    try:
        with Client(cluster if cluster is not None else scheduler) as client:
            futures = [
                client.submit(calibration_task, data, lo, hi, worker_cache, pure=False)
                for lo, hi in todo
            ]
            try:
                for future in dask_as_completed(futures):
                    store(*future.result())
            except BaseException:
                client.cancel(futures)
                raise
    finally:
        if cluster is not None:
            cluster.close()
