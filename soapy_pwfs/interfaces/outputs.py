"""The run folder (docs/design.md, section 5): resolved config, summary, telemetry, figures.

:func:`check_run_folder` runs before any computation: it refuses an ``--out`` that is
a file, lies under a file, cannot be written, or is a non-empty folder that is not a
run folder. :func:`write_run` writes everything into a fresh hidden folder beside the
target (``.NAME.PID.XXXX.partial``) and publishes it with a rename, replacing an
existing run folder as a whole: a failure or a kill while writing leaves the old
folder (or nothing) under the target name, never a mix of old and new files.
"""

from __future__ import annotations

import contextlib
import json
import platform
import shutil
from collections.abc import Iterator
from pathlib import Path

import aotools
import numba
import numpy as np
import pyfftw
import scipy

from soapy_pwfs._version import __version__
from soapy_pwfs.analysis.og_figures import plot_estimated_gains
from soapy_pwfs.analysis.run_budget import run_error_budget, write_budget_figures
from soapy_pwfs.assembly.build import Components
from soapy_pwfs.assembly.plan import resolve
from soapy_pwfs.config.loader import dump_config
from soapy_pwfs.config.schema import SimulationConfig
from soapy_pwfs.control.dither import optical_gain_source
from soapy_pwfs.errors import ConfigError, OutputError
from soapy_pwfs.interfaces.info import derived_quantities
from soapy_pwfs.runtime.cache import (
    LockHeldError,
    atomic_write_text,
    exclusive_lock,
    json_safe,
    probe_writable,
    publish_folder,
    remove_dead_staging,
    staging_folder,
)
from soapy_pwfs.runtime.telemetry import LoopResult

#: Files that make a folder a run folder (which a new run may replace).
RUN_FOLDER_FILES = ("summary.json", "telemetry.npz", "config.yaml")
#: Figures, config and summary of a run folder, above its telemetry arrays (bytes).
RUN_FOLDER_FIXED_BYTES = 8 * 2**20


def run_folder_bytes(config: SimulationConfig, derived: dict | None = None) -> int:
    """Upper estimate of the size on disk of ``config``'s run folder, in bytes.

    The float32 telemetry counted uncompressed (random-looking numbers do not
    compress): with ``output.save_modal_telemetry``, true and measured modes and each
    band's reconstruction per frame; the on-line optical gains; the long-exposure PSF
    and the last detector frames; plus :data:`RUN_FOLDER_FIXED_BYTES` for figures,
    config and summary. ``derived``: :func:`~soapy_pwfs.interfaces.info.derived_quantities` of
    ``config`` when the caller has it already.
    """
    sampling = (derived if derived is not None else derived_quantities(resolve(config)))["sampling"]
    frames, n_modes = config.loop.frames, config.dm.n_modes
    n_bands = len(config.wfs.wavelengths_nm)
    modal_arrays = (2 + n_bands if config.output.save_modal_telemetry else 0) + n_bands
    science_px = sampling["phase_px_across_pupil"] * config.science.padding
    images = science_px**2 + n_bands * sampling["detector_frame_px"] ** 2
    return 4 * (frames * (4 + n_modes * modal_arrays) + images) + RUN_FOLDER_FIXED_BYTES


def _through_link(out: Path) -> Path:
    """``out``, or the folder it links to: a run is written where the link points."""
    if not out.is_symlink():
        return out
    try:
        return out.resolve(strict=False)
    except (OSError, RuntimeError) as exc:  # a loop of links
        raise ConfigError("--out", f"{out} is a link that cannot be followed ({exc})") from None


def check_run_folder(out: Path, needed_bytes: int = 0) -> Path:
    """Check that ``out`` can become a run folder, before anything is computed.

    Creates missing parent folders and proves the parent writable; with
    ``needed_bytes`` (see :func:`run_folder_bytes`), also that its disk has room, so
    that a long run is not lost to a full disk at its end. A symbolic link is followed:
    the returned path, where the run is written, is the folder it points to (so the
    link keeps pointing at the new run and no renamed link is left behind).

    Raises
    ------
    ConfigError
        Naming ``--out`` and what to do.
    """
    out = _through_link(Path(out))
    if out.exists() and not out.is_dir():
        raise ConfigError("--out", f"{out} is an existing file, not a folder; choose another path")
    if out.is_dir() and any(out.iterdir()):
        if not any((out / name).exists() for name in RUN_FOLDER_FILES):
            raise ConfigError(
                "--out",
                f"{out} is a non-empty folder that is not a run folder; it would be replaced: "
                "choose a new or empty folder",
            )
    ancestor = out.parent
    while not ancestor.exists() and ancestor != ancestor.parent:
        ancestor = ancestor.parent
    if not ancestor.is_dir():
        raise ConfigError("--out", f"{ancestor} is a file, so {out} cannot be created under it")
    try:
        probe_writable(out.parent)
    except OSError as exc:
        raise ConfigError(
            "--out", f"cannot write in {out.parent} ({exc.strerror or exc}); choose another path"
        ) from None
    free = shutil.disk_usage(out.parent).free
    if needed_bytes and free < needed_bytes:
        raise ConfigError(
            "--out",
            f"{out.parent} has {free / 2**20:.0f} MiB free and this run folder needs about "
            f"{needed_bytes / 2**20:.0f} MiB: free some space, choose another --out, or set "
            "output.save_modal_telemetry=false (the per-frame modal arrays are most of it)",
        )
    remove_dead_staging(out)
    return out


@contextlib.contextmanager
def run_folder_lock(out: Path) -> Iterator[None]:
    """Be the only writer of run folder ``out`` for the block (before set-up to publish).

    Two runs to one ``--out`` would both compute and report "wrote", and the first
    would silently vanish under the second; the second is refused at once instead.

    Raises
    ------
    ConfigError
        Naming ``--out`` and the pid of the process writing it.
    """
    out = _through_link(Path(out))
    out.parent.mkdir(parents=True, exist_ok=True)
    try:
        with exclusive_lock(out.parent / f".{out.name}.lock"):
            yield
    except LockHeldError as exc:
        raise ConfigError(
            "--out",
            f"{out} is being written by another soapy_pwfs run ({exc.owner}): wait for it "
            "to finish or choose another --out",
        ) from None


def versions() -> dict[str, str]:
    """Versions of the package and the libraries that shape its numbers."""
    return {
        "soapy_pwfs": __version__,
        "python": platform.python_version(),
        "numpy": np.__version__,
        "scipy": scipy.__version__,
        "pyfftw": pyfftw.__version__,
        "aotools": getattr(aotools, "__version__", "unknown"),
        "numba": numba.__version__,
        "machine": platform.machine(),
    }


def write_json(path: Path, data: dict) -> None:
    """JSON with NaN/inf spelled as strings."""
    atomic_write_text(path, json.dumps(json_safe(data), indent=2) + "\n")


def summary_dict(
    components: Components, result: LoopResult, derived: dict, budget: dict | None = None
) -> dict:
    """Everything summary.json holds (``budget``: :func:`run_error_budget`'s, made here
    when not given)."""
    cfg = components.config
    if budget is None:
        budget = run_error_budget(components, result)
    control = components.control
    return {
        "name": cfg.name,
        "seed": cfg.seed,
        "frames": len(result.strehl),
        "burn_in_frames": cfg.loop.burn_in_frames,
        **result.summary(cfg.loop.burn_in_frames),
        "marechal_from_mean_rms": (
            components.science.marechal(
                float(np.mean(result.residual_rms_nm[cfg.loop.burn_in_frames :]))
            )
            if len(result.residual_rms_nm) > cfg.loop.burn_in_frames
            else None
        ),
        "photons_per_frame_per_band": components.photons_per_band,
        "wavelengths_nm": list(cfg.wfs.wavelengths_nm),
        # a pair outside the paper's schemes is named band reduction + reconstructor
        "scheme": cfg.control.scheme or components.plan.scheme.name,
        "control": {
            "n_singular_values_removed": control.n_removed,
            "modes_removed": list(control.removed_modes),
            "condition_number": control.condition_number,
        },
        "n_slopes": components.sensor.n_slopes,
        "modal_gains": cfg.control.modal_gains,
        **_optical_gain_source(cfg),
        "error_budget_nm": budget,
        **_online_gain_summary(result),
        "setup_seconds": result.timings_s,
        "derived": derived,
        "versions": versions(),
    }


def _optical_gain_source(cfg) -> dict:
    """Where optimized gains took their optical gains (oracle or realizable)."""
    if cfg.control.modal_gains != "optimized":
        return {}
    return {"optical_gains_from": optical_gain_source(cfg.control)}


def _online_gain_summary(result: LoopResult) -> dict:
    """Last on-line optical gains, averaged over blocks of 100 KL modes, per band."""
    gains = result.estimated_optical_gains
    if gains is None or not len(gains):
        return {}
    last = gains[-1]
    blocks = [(lo, min(lo + 100, last.shape[1])) for lo in range(0, last.shape[1], 100)]
    return {
        "optical_gains_online": {
            "mode_blocks": [f"{lo}-{hi - 1}" for lo, hi in blocks],
            "per_band": [[float(row[lo:hi].mean()) for lo, hi in blocks] for row in last],
        }
    }


def write_run(
    out_dir: Path, components: Components, result: LoopResult, derived: dict, figures: bool = True
) -> Path:
    """Write the run folder (staged beside it, then renamed into place) and return it.

    Raises
    ------
    ConfigError
        When ``out_dir`` cannot become a run folder (see :func:`check_run_folder`).
    OutputError
        When writing fails (full disk, ...); nothing is left under ``out_dir`` that was
        not there before, and no staging folder remains.
    """
    out_dir = check_run_folder(out_dir)  # never replace a folder that is not a run's
    try:
        with staging_folder(out_dir) as staging:
            _write_files(staging, components, result, derived, figures)
            publish_folder(staging, out_dir)
    except OSError as exc:
        raise OutputError(
            f"could not write the run folder {out_dir}: {exc.strerror or exc}"
        ) from exc
    return out_dir


def _write_files(
    out_dir: Path, components: Components, result: LoopResult, derived: dict, figures: bool
) -> None:
    cfg = components.config
    atomic_write_text(out_dir / "config.yaml", dump_config(cfg))
    arrays: dict[str, np.ndarray] = {
        "strehl": result.strehl,
        "residual_rms_nm": result.residual_rms_nm,
        "long_exposure_psf": result.long_exposure_psf.astype(np.float32),
        "last_frames": result.last_frames.astype(np.float32),
        "singular_values": components.control.singular_values,
        "photons_per_band": components.photons_per_band,
    }
    if result.true_modes_nm is not None:
        arrays["true_modes_nm"] = result.true_modes_nm
        arrays["measured_modes_nm"] = result.measured_modes_nm
    if result.band_measured_modes_nm is not None:
        arrays["band_measured_modes_nm"] = result.band_measured_modes_nm
    if result.stream_telemetry is not None:
        arrays |= {
            f"stream_{k}": v
            for k, v in result.stream_telemetry.items()
            if isinstance(v, np.ndarray)
        }
    if result.estimated_optical_gains is not None:
        arrays["estimated_optical_gains"] = result.estimated_optical_gains
    if result.modal_gain_updates is not None:
        arrays |= result.modal_gain_updates
    if result.budget_optical_gains is not None:
        arrays["budget_optical_gains"] = result.budget_optical_gains
    np.savez_compressed(out_dir / "telemetry.npz", **arrays)
    budget = run_error_budget(components, result)
    if figures:
        # matplotlib is imported only when figures are drawn (--no-figures runs,
        # sweeps and tests do without its import time).
        from soapy_pwfs.analysis.figures import run_figures

        run_figures(out_dir, components, result)
        if result.estimated_optical_gains is not None and len(result.estimated_optical_gains):
            plot_estimated_gains(
                out_dir / "optical_gains_online.png",
                result.estimated_optical_gains[-1],
                cfg.wfs.wavelengths_nm,
                title=f"On-line optical gains at frame {len(result.estimated_optical_gains)}",
            )
        write_budget_figures(out_dir, components, result, budget)
    # Last: a folder with summary.json is complete.
    write_json(out_dir / "summary.json", summary_dict(components, result, derived, budget))
