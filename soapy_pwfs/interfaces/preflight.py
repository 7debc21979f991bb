"""Checks run before anything is built: resources, input and output paths.

They catch what the schema and the plan cannot (a run whose telemetry would not fit in
memory, an output path that cannot be written, a damaged input run folder). Each
failure is a :class:`ConfigError` naming the key, option or path. The advice about a
configuration itself (sampling, frames without light) is the plan's
(:attr:`soapy_pwfs.assembly.Plan.warnings`).
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from soapy_pwfs.config.schema import SimulationConfig
from soapy_pwfs.config.strict_yaml import short_repr
from soapy_pwfs.errors import ConfigError
from soapy_pwfs.runtime.cache import probe_writable


def physical_memory_bytes() -> int:
    """Physical memory of this machine (bytes; 16 GiB when unknown)."""
    try:
        return int(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES"))
    except (ValueError, OSError, AttributeError):  # pragma: no cover - not POSIX
        return 16 * 2**30


def telemetry_bytes(config: SimulationConfig) -> int:
    """Memory the loop's telemetry takes for ``loop.frames`` frames (bytes).

    Per frame: Strehl and RMS histories (two Python floats in lists, ~64 B) and, with
    ``output.save_modal_telemetry``, true and measured modes and the per-band
    reconstructions (float32).
    """
    frames = config.loop.frames
    per_frame = 64
    if config.output.save_modal_telemetry:
        n_bands = len(config.wfs.wavelengths_nm)
        per_frame += 4 * config.dm.n_modes * (2 + (n_bands if n_bands > 1 else 0))
    return frames * per_frame


def check_resources(config: SimulationConfig, memory_bytes: int | None = None) -> None:
    """Refuse a run whose telemetry needs more than half of the physical memory.

    Raises
    ------
    ConfigError
        Naming ``loop.frames`` and the fix.
    """
    memory = physical_memory_bytes() if memory_bytes is None else memory_bytes
    need = telemetry_bytes(config)
    if need > memory / 2:
        fix = (
            "lower loop.frames or set output.save_modal_telemetry: false"
            if config.output.save_modal_telemetry
            else "lower loop.frames"
        )
        raise ConfigError(
            "loop.frames",
            f"{config.loop.frames} frames need {need / 2**30:.3g} GiB of telemetry, more than "
            f"half of this machine's {memory / 2**30:.0f} GiB; {fix}",
        )


def setup_memory_bytes(plan) -> dict[str, int]:
    """The largest arrays a pyramid's set-up allocates, estimated from its plan [bytes].

    The focal planes (one
    complex FFT grid per band or wavelength sample, plus the propagator's work
    buffers), the dense KL basis (``dm.basis: kl``: modes x phase pixels, float32, about
    three times that while aotools makes it) and the interaction and control matrices
    (float64). An order-of-magnitude bound for refusing impossible inputs before any
    work, not a measurement (``soapy_pwfs bench`` measures).
    """
    sampling = plan.wfs.describe().get("sampling", {})
    if "fft_size_px" not in sampling:
        return {}
    config = plan.config
    fft = int(sampling["fft_size_px"])
    n_phase = int(sampling["phase_px_across_pupil"])
    pupil_px = int(sampling["detector_pupil_px"])
    channels = (
        sum(config.wfs.spectral_samples)
        if config.wfs.spectral_samples
        else len(config.wfs.wavelengths_nm)
    )
    out = {"focal planes": 16 * fft**2 * (channels + 4)}
    if config.dm.basis == "kl":
        out["KL basis"] = 3 * 4 * config.dm.n_modes * n_phase**2
    slopes = 2 * int(0.8 * pupil_px**2) * len(config.wfs.wavelengths_nm)
    out["interaction matrix"] = 2 * 8 * slopes * config.dm.n_modes
    return out


def check_setup_memory(plan, memory_bytes: int | None = None) -> None:
    """Refuse a set-up whose estimated arrays (:func:`setup_memory_bytes`) exceed 80 %
    of the physical memory, naming the key of the largest, before any work.

    Raises
    ------
    ConfigError
    """
    parts = setup_memory_bytes(plan)
    if not parts:
        return
    memory = physical_memory_bytes() if memory_bytes is None else memory_bytes
    need = sum(parts.values())
    if need <= 0.8 * memory:
        return
    name, largest = max(parts.items(), key=lambda item: item[1])
    # The keys that size the arrays; the one furthest above its default is named.
    from soapy_pwfs.config.schema import DMConfig

    config = plan.config
    wfs_defaults = type(config.wfs)()  # the pyramid's own settings class
    sizes = {
        "wfs.oversampling": (config.wfs.oversampling, wfs_defaults.oversampling),
        "wfs.detector_pupil_px": (config.wfs.detector_pupil_px, wfs_defaults.detector_pupil_px),
        "dm.n_modes": (config.dm.n_modes, DMConfig().n_modes),
    }
    key = max(sizes, key=lambda k: sizes[k][0] / sizes[k][1])
    others = ", ".join(f"{k} {v}" for k, (v, _) in sizes.items() if k != key)
    hint = "; or dm.basis: actuator_kl, which keeps no dense basis" if name == "KL basis" else ""
    raise ConfigError(
        key,
        f"the set-up needs about {need / 2**30:.3g} GiB ({name} {largest / 2**30:.3g} GiB), "
        f"more than this machine's {memory / 2**30:.0f} GiB can hold; lower {key} (now "
        f"{sizes[key][0]}; with {others}){hint}",
    )


#: Most photons per frame and band a run takes: numpy's Poisson draws fail near 1e19,
#: and a magnitude -5 star sends the 8 m pyramid of conf/pwfs_1700.yaml 4e10 per frame.
MAX_PHOTONS_PER_FRAME = 1e15


def check_photon_flux(plan) -> None:
    """Refuse a flux the photon draws cannot take, before any work.

    Raises
    ------
    ConfigError
        Naming ``photometry.photons_per_frame`` when it is given, else
        ``photometry.magnitude``.
    """
    import numpy as np

    photons = np.asarray(plan.photons_per_band, dtype=float)
    if photons.size and np.max(photons) > MAX_PHOTONS_PER_FRAME:
        given = plan.config.photometry.photons_per_frame is not None
        key = "photometry.photons_per_frame" if given else "photometry.magnitude"
        raise ConfigError(
            key,
            f"gives {np.max(photons):.3g} photons per frame in a band, more than the "
            f"{MAX_PHOTONS_PER_FRAME:.0e} a run can draw (magnitude -5 sends conf/pwfs_1700.yaml "
            "4e10); use a fainter star or fewer photons",
        )


def check_output_dir(path: Path, option: str = "--out") -> Path:
    """An output folder that exists as a folder or can be created and written."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise ConfigError(option, f"{path} is an existing file, not a folder")
    ancestor = path
    while not ancestor.exists() and ancestor != ancestor.parent:
        ancestor = ancestor.parent
    if not ancestor.is_dir():
        raise ConfigError(option, f"{ancestor} is a file, so {path} cannot be created")
    try:
        probe_writable(path)
    except OSError as exc:
        raise ConfigError(option, f"cannot write in {path} ({exc.strerror or exc})") from None
    return path


def check_output_file(path: Path, option: str = "--out", suffixes=None) -> Path:
    """An output file whose folder is writable (and whose suffix is one of ``suffixes``)."""
    path = Path(path)
    if suffixes and path.suffix.lower() not in suffixes:
        raise ConfigError(option, f"{path}: the file name must end in one of {', '.join(suffixes)}")
    if path.is_dir():
        raise ConfigError(option, f"{path} is a folder; give a file name")
    check_output_dir(path.parent, option)
    return path


def check_config_outputs(config: SimulationConfig) -> None:
    """Every file a configuration itself names as an output, checked like ``--out``.

    Today ``frame_builder.photon_table_path``: a folder, a path under a file or an
    unwritable place would otherwise be found only when the table is written, after
    the whole loop.

    Raises
    ------
    ConfigError
        Naming the key.
    """
    table = config.frame_builder.photon_table_path
    if table is not None:
        check_output_file(Path(table), "frame_builder.photon_table_path", suffixes=(".npz",))


def check_run_dir(run: str, need_modes: bool = False) -> Path:
    """A readable run folder written by ``soapy_pwfs run``.

    With ``need_modes`` (``gains``), the modal telemetry is read and checked too: each
    array readable, of the shape the run's summary implies, and finite.
    """
    path = Path(run)
    if not path.is_dir():
        raise ConfigError(run, "is not a run folder (no such folder)")
    for name in ("telemetry.npz", "summary.json"):
        if not (path / name).is_file():
            raise ConfigError(run, f"is not a complete run folder (no {name})")
    try:
        summary = json.loads((path / "summary.json").read_text())
        if not isinstance(summary, dict):
            raise ValueError("not a JSON object")
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise ConfigError(run, f"summary.json is damaged ({short_repr(str(exc))})") from None
    try:
        with np.load(path / "telemetry.npz", allow_pickle=False) as data:
            files = set(data.files)
            series = {}
            for name in ("strehl", "residual_rms_nm"):
                if name not in files:
                    raise ValueError(f"no '{name}' array")
                series[name] = data[name]
    except Exception as exc:
        raise ConfigError(
            run, f"telemetry.npz is damaged ({type(exc).__name__}: {short_repr(str(exc))})"
        ) from None
    _check_time_series(series, summary, run)
    if need_modes:
        if "true_modes_nm" not in files:
            raise ConfigError(
                run,
                "has no modal telemetry: rerun with --set output.save_modal_telemetry=true",
            )
        _check_modal_telemetry(path, summary, run)
    return path


def _check_time_series(series: dict[str, np.ndarray], summary: dict, run: str) -> None:
    """``strehl`` and ``residual_rms_nm``: numbers, one per frame, not all NaN."""
    lengths = set()
    for name, array in series.items():
        if array.ndim != 1 or not np.issubdtype(array.dtype, np.number):
            raise ConfigError(
                run,
                f"telemetry.npz: '{name}' is not a series of numbers (dtype {array.dtype}, "
                f"shape {array.shape}); rerun the run",
            )
        if array.size and not np.any(np.isfinite(array)):
            raise ConfigError(run, f"telemetry.npz: '{name}' holds no finite value; rerun the run")
        lengths.add(array.size)
    frames = summary.get("frames")
    if len(lengths) > 1 or (isinstance(frames, int) and lengths and frames not in lengths):
        raise ConfigError(
            run,
            f"telemetry.npz: the series have {sorted(lengths)} frames where summary.json "
            f"says {frames!r}; the files are of different runs: rerun the run",
        )


#: Modal arrays of a run folder and their dimensions (frames, [bands,] modes).
_MODAL_ARRAYS = {"true_modes_nm": 2, "measured_modes_nm": 2, "band_measured_modes_nm": 3}


def _check_modal_telemetry(path: Path, summary: dict, run: str) -> None:
    """The modal arrays ``gains`` reads: readable, consistent shapes, finite."""
    burn = summary.get("burn_in_frames")
    waves = summary.get("wavelengths_nm")
    if isinstance(burn, bool) or not isinstance(burn, int) or burn < 0:
        raise ConfigError(run, "summary.json is damaged (no valid burn_in_frames)")
    shapes: dict[str, tuple[int, ...]] = {}
    with np.load(path / "telemetry.npz", allow_pickle=False) as data:
        for name, ndim in _MODAL_ARRAYS.items():
            if name not in data.files:
                continue
            try:
                array = data[name]
            except Exception as exc:  # torn or bit-flipped member (zlib, CRC)
                raise ConfigError(
                    run,
                    f"telemetry.npz: '{name}' is damaged ({type(exc).__name__}: "
                    f"{short_repr(str(exc))}); rerun the run",
                ) from None
            if array.ndim != ndim or not np.issubdtype(array.dtype, np.floating):
                raise ConfigError(
                    run,
                    f"telemetry.npz: '{name}' is damaged ({array.dtype} array of shape "
                    f"{array.shape}, expected {ndim}-D floats); rerun the run",
                )
            if not np.all(np.isfinite(array)):
                raise ConfigError(run, f"telemetry.npz: '{name}' holds NaN or inf; rerun the run")
            shapes[name] = array.shape
    true, measured = shapes["true_modes_nm"], shapes.get("measured_modes_nm")
    if measured != true:
        raise ConfigError(
            run,
            f"telemetry.npz is damaged: measured_modes_nm has shape {measured}, "
            f"true_modes_nm {true}; rerun the run",
        )
    if true[0] <= burn:
        raise ConfigError(
            run, f"has {true[0]} frames of modal telemetry, none after burn-in ({burn} frames)"
        )
    bands = shapes.get("band_measured_modes_nm")
    if bands is not None and (
        (bands[0], bands[2]) != true or not isinstance(waves, list) or len(waves) != bands[1]
    ):
        raise ConfigError(
            run,
            f"telemetry.npz is damaged: band_measured_modes_nm has shape {bands} for "
            f"{true[0]} frames, {true[1]} modes and wavelengths {short_repr(waves)}",
        )
