"""One configuration's commands: ``run``, ``info`` and ``calibrate``."""

from __future__ import annotations

import argparse
import contextlib
import json
import signal
import sys
import threading
import time
from pathlib import Path

from soapy_pwfs.cli.common import (
    EXIT_OK,
    Progress,
    interrupted_status,
    load_plan_of,
    warn,
    with_config,
)
from soapy_pwfs.errors import OutputError
from soapy_pwfs.interfaces import preflight
from soapy_pwfs.runtime import stop_requests


def cmd_info(args) -> int:
    """Print derived quantities."""
    from soapy_pwfs.interfaces.info import derived_quantities, info_lines

    plan = load_plan_of(args, allocates=False)
    info = derived_quantities(plan)
    if args.json:
        print(json.dumps(info, indent=2))
        return 0
    for line in info_lines(plan, info, args.config):
        print(line)
    return 0


def _fmt(value, spec: str) -> str:
    return "n/a" if value is None else format(value, spec)


def cmd_run(args) -> int:
    """Build, run and write a run folder."""
    # Everything the run needs is imported here, before the run folder is locked: a
    # Ctrl-C or SIGTERM during the set-up then never lands inside a module's import.
    from soapy_pwfs.interfaces.info import derived_quantities
    from soapy_pwfs.interfaces.outputs import check_run_folder, run_folder_bytes, run_folder_lock
    from soapy_pwfs.loop import Simulation  # noqa: F401 (imported for _run_and_write)

    plan = load_plan_of(args)
    config = plan.config
    derived = derived_quantities(plan)
    out = Path(args.out) if args.out else Path("runs") / f"{config.name}_seed{config.seed}"
    # every output path before anything is computed: the run folder (room included)
    # and the files the configuration names
    check_run_folder(out, run_folder_bytes(config, derived))
    preflight.check_config_outputs(config)
    with run_folder_lock(out):  # a second run to the same --out is refused, naming us
        return _run_and_write(args, plan, derived, out)


def _run_and_write(args, plan, derived: dict, out: Path) -> int:
    """The body of ``run`` once its outputs are checked and locked."""
    from soapy_pwfs.interfaces.outputs import write_run  # loaded by cmd_run already
    from soapy_pwfs.loop import Simulation

    config = plan.config
    print(f"soapy_pwfs run: {args.config} -> {out}", file=sys.stderr)
    t0 = time.perf_counter()
    sim = Simulation(plan, progress=Progress("calibration (modes)"))
    print(
        f"set-up {time.perf_counter() - t0:.1f} s "
        f"({', '.join(f'{k} {v:.1f}' for k, v in sim.components.timings_s.items())})",
        file=sys.stderr,
    )
    bar = Progress("closed loop (frames)")
    result = sim.run(on_frame=lambda k, n, s: bar(k + 1, n, f"Strehl {s:.3f}"))
    summary = result.summary(config.loop.burn_in_frames)
    try:
        with _signals_deferred() as stops:  # a second Ctrl-C must not drop the frames
            write_run(
                out,
                sim.components,
                result,
                derived,
                figures=config.output.figures and not args.no_figures,
            )
    except OutputError:
        # The disk filled up (or the folder went) while the run was being written:
        # the numbers of the finished run still reach the user.
        rescued = json.dumps({"out": str(out), "seed": config.seed, **summary}, default=str)
        print(
            f"soapy_pwfs: the run finished but was not saved; its summary: {rescued}",
            file=sys.stderr,
        )
        raise
    if stops:
        print(
            "soapy_pwfs: stopped while the run folder was written: it was completed first",
            file=sys.stderr,
        )
    if result.empty_frames:
        warn(
            f"{result.empty_frames} of {len(result.strehl)} frames had no detected counts: "
            "their slopes are 0 and the loop held its command"
        )
    if result.interrupted:
        print(
            f"interrupted after {len(result.strehl)} frames: those frames are saved in {out}",
            file=sys.stderr,
        )
    if "note" in summary:
        print(f"soapy_pwfs: {summary['note']}", file=sys.stderr)
    print(
        f"long-exposure Strehl {_fmt(summary['long_exposure_strehl'], '.4f')} at "
        f"{config.science.wavelength_nm:g} nm, residual "
        f"{_fmt(summary['residual_rms_nm_mean'], '.1f')} nm RMS, "
        f"{summary['seconds_per_frame'] * 1e3:.1f} ms/frame; wrote {out}"
    )
    return interrupted_status() if result.interrupted or stops else EXIT_OK


@contextlib.contextmanager
def _signals_deferred():
    """Hold SIGINT/SIGTERM off while a finished run is written; yields the signals caught.

    The first Ctrl-C ends the loop and the frames are written; a second one (or a
    batch system's SIGTERM) during the write would remove the staging folder and lose
    them. It is noted instead, said once the run folder is complete, and the command
    then exits 130/143.
    """

    caught: list[int] = []
    if threading.current_thread() is not threading.main_thread():
        yield caught
        return

    def defer(signum, frame):  # no print here: it could re-enter a write to stderr
        caught.append(signum)
        stop_requests.note(signum)

    previous = {sig: signal.signal(sig, defer) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield caught
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def cmd_calibrate(args) -> int:
    """Measure the interaction matrix chunk by chunk into the cache (resumable)."""
    from soapy_pwfs.assembly.calibration_tasks import spread_calibration
    from soapy_pwfs.runtime.scheduler_check import check_scheduler

    plan = load_plan_of(args)
    check_scheduler(args.scheduler)
    t0 = time.perf_counter()
    interaction = spread_calibration(
        plan.config, args.scheduler, report=lambda line: print(line, file=sys.stderr, flush=True)
    )
    print(
        f"interaction matrix {interaction.shape[0]} slopes x {interaction.shape[1]} modes "
        f"in the cache ({time.perf_counter() - t0:.1f} s); 'soapy_pwfs run' reads it"
    )
    return EXIT_OK


def add_run_command(sub, common: argparse.ArgumentParser) -> None:
    """``soapy_pwfs run``."""
    p = sub.add_parser("run", parents=[common], help="run a closed loop and write a run folder")
    with_config(p)
    p.add_argument("--frames", type=int, help="frames to simulate (loop.frames)")
    p.add_argument("--seed", type=int, help="random seed (seed)")
    p.add_argument("--out", help="output folder (default runs/NAME_seedSEED)")
    p.add_argument("--no-figures", action="store_true", help="skip PNG figures")
    p.set_defaults(func=cmd_run)


def add_info_command(sub, common: argparse.ArgumentParser) -> None:
    """``soapy_pwfs info``."""
    p = sub.add_parser("info", parents=[common], help="print derived quantities of a configuration")
    with_config(p)
    p.add_argument("--json", action="store_true", help="machine-readable output")
    p.set_defaults(func=cmd_info)


def add_calibrate_command(sub, common: argparse.ArgumentParser) -> None:
    """``soapy_pwfs calibrate``."""
    p = sub.add_parser(
        "calibrate",
        parents=[common],
        help="measure a configuration's interaction matrix into the cache, in chunks "
        "(resumable; on a process pool or Dask)",
    )
    with_config(p)
    p.add_argument(
        "--scheduler",
        default="serial",
        help="serial, processes, dask (a local cluster) or a Dask scheduler address "
        "(tcp://host:8786)",
    )
    p.set_defaults(func=cmd_calibrate)
