"""The benchmark cases that time one thing each (each run in its own process)."""

from __future__ import annotations

import resource
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

from soapy_pwfs.assembly import load_config
from soapy_pwfs.bench.fft_floor import fft_implementations, honest_floor
from soapy_pwfs.bench.timing import checked_timings, repeat_ms
from soapy_pwfs.config.profiles import shortened_burn_in
from soapy_pwfs.loop import Simulation
from soapy_pwfs.optics import PolychromaticPyramid, make_geometry
from soapy_pwfs.optics.fft import FFTBackend
from soapy_pwfs.runtime.cache import WisdomFile
from soapy_pwfs.runtime.threads import single_threaded_blas


def shipped_path(name: str) -> str:
    """Path of a shipped configuration (installed with the package, in a wheel too)."""
    from soapy_pwfs.interfaces.shipped import get_shipped

    return str(get_shipped(name).path)


def wfs_case(
    detector_pupil_px: int,
    oversampling: int,
    wavelengths_nm,
    repeats: int,
    points=None,
    precision: str = "single",
) -> dict:
    """Time one noiseless frame of a polychromatic pyramid and its FFT floor."""

    geometry = make_geometry(detector_pupil_px, oversampling, 4)
    backend = FFTBackend(precision, wisdom=WisdomFile.default(precision))
    t0 = time.perf_counter()
    pyramid = PolychromaticPyramid(
        list(wavelengths_nm),
        8.0,
        0.08,
        geometry,
        central_obstruction=0.14,
        n_modulation_points=points,
        backend=backend,
    )
    rng = np.random.default_rng(0)
    opd = 50.0 * rng.standard_normal((geometry.n_phase, geometry.n_phase))
    with single_threaded_blas():
        pyramid.intensity(opd)  # plans and JIT
        setup_s = time.perf_counter() - t0
        prop = pyramid.propagator
        n_items = int(prop.n_points.sum())
        per_chunk = prop._items_per_chunk(n_items)
        separable = prop.method == "separable"
        implementations = fft_implementations(geometry.fft_size, n_items, per_chunk, precision)
        own_transforms = _own_fft_transforms(prop) if separable else None
        floor = honest_floor(
            implementations,
            repeats,
            n_items,
            own_ms=(lambda: min(_own_fft_times(prop, repeats))) if separable else None,
            own_transforms=own_transforms,
        )
        fastest = implementations[floor["implementation"]]
        floors = {"fft_floor": lambda: repeat_ms(fastest, repeats)}
        if separable:
            floors["own_fft"] = lambda: _own_fft_times(prop, repeats)
        # The batched path runs the floor's transforms; the separable one its own.
        timing = checked_timings(
            lambda: repeat_ms(lambda: pyramid.intensity(opd), repeats),
            floors,
            contained="own_fft" if separable else "fft_floor",
        )
        frame_ms = timing["case"]["min_ms"]
        floor_ms = min(floor["floor_ms"], timing["fft_floor"]["min_ms"])
        own_fft_ms = timing["own_fft"]["min_ms"] if separable else None
        unreliable = timing["unreliable"] or floor["unreliable"]
        trusted = unreliable is None
    return {
        "case": "wfs",
        "detector_pupil_px": detector_pupil_px,
        "phase_px": geometry.n_phase,
        "fft_size": geometry.fft_size,
        "bands_nm": list(wavelengths_nm),
        "points": [int(p) for p in prop.n_points],
        "precision": precision,
        "threads": backend.threads,
        "fft": backend.name,
        "wfs_frame_ms": frame_ms,
        "fft_floor_ms": floor_ms,
        "fft_floor_implementation": floor["implementation"],
        "fft_floor_per_implementation_ms": floor["per_implementation_ms"],
        "floor_transforms": n_items,
        "own_fft_transforms": own_transforms,
        "ms_per_point": frame_ms / n_items,
        "floor_ms_per_point": floor_ms / n_items,
        "ratio_to_floor": frame_ms / floor_ms if trusted else None,
        "own_fft_ms": own_fft_ms,
        "ratio_to_own_fft": frame_ms / own_fft_ms if own_fft_ms and trusted else None,
        "wfs_frame_median_ms": timing["case"]["median_ms"],
        "wfs_frame_spread": timing["case"]["spread"],
        "fft_floor_spread": timing["fft_floor"]["spread"],
        "timing_attempts": timing["attempts"],
        "floor_attempts": floor["attempts"],
        "unreliable": unreliable,
        "setup_s": setup_s,
        "peak_rss_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
    }


def _own_fft_transforms(prop) -> float:
    """The 2-D transforms the separable path's own FFTs amount to: its 1-D transforms
    of length ``n`` over ``2 n`` (a 2-D transform is ``2 n`` of them)."""
    rows = pairs = 0
    for row_field, _, _, pair_group, _ in prop._separable_schedule(1):
        rows += len(row_field)
        pairs += len(pair_group)
    # per row field: a row stage and a column stage; per +-theta pair: one column stage
    return (2 * rows + pairs) / 2


def _own_fft_times(prop, repeats: int) -> list[float]:
    """The separable path's own row and column FFTs alone, on its worker threads."""
    schedule = prop._separable_schedule(1)
    workers = prop._workers()
    size = prop.fft_size

    def run(backend, part) -> None:
        for row_field, _, _, pair_group, _ in part:
            row = backend.plan((len(row_field), size, size), False, axes=(-1,))
            row.execute()
            if len(pair_group):
                backend.plan((len(pair_group), size, size), False, axes=(-2,)).execute()
            backend.plan((len(row_field), size, size), False, axes=(-2,), on=row).execute()

    with ThreadPoolExecutor(max_workers=len(workers)) as pool:

        def all_parts() -> None:
            futures = [
                pool.submit(run, w, schedule[i :: len(workers)]) for i, w in enumerate(workers)
            ]
            for f in futures:
                f.result()

        return repeat_ms(all_parts, repeats)


def loop_case(
    config_path: str,
    frames: int,
    overrides: dict | None = None,
    label: str | None = None,
    cache_dir: str | None = None,
    overhead_rounds: int = 5,
    overhead_frames: int = 20,
) -> dict:
    """Set-up times and seconds per closed-loop frame of a configuration
    (``overrides``: dotted keys, e.g. a single-band scheme of a two-band file).

    ``cache_dir`` None: an empty temporary cache (the set-up times are a first run's);
    a folder: that cache (a calibration it holds is read, not timed again).
    """
    with tempfile.TemporaryDirectory() as scratch:
        config = load_config(
            config_path,
            {
                **(overrides or {}),
                "loop.frames": frames,
                "loop.burn_in_frames": shortened_burn_in(frames),
            },
        )
        t0 = time.perf_counter()
        sim = Simulation(config, cache_dir=Path(cache_dir or scratch))
        build_s = time.perf_counter() - t0
        sim.run(frames=min(5, frames))
        result = sim.run()
        overhead = loop_overhead(sim, overhead_rounds, overhead_frames)
        mirror_bytes = getattr(sim.components.dm, "nbytes", None)
    return {
        "case": "loop",
        "label": label,
        "overrides": overrides or {},
        "config": config_path,
        "bands_nm": list(config.wfs.wavelengths_nm),
        "n_modes": config.dm.n_modes,
        "build_s": build_s,
        "setup_s": sim.components.timings_s,
        "seconds_per_frame": result.seconds_per_frame,
        "frames": frames,
        "long_exposure_strehl": result.long_exposure_strehl,
        **overhead,
        "dm_basis": config.dm.basis,
        "dm_mib": None if mirror_bytes is None else mirror_bytes / 2**20,
        "peak_rss_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
    }


def elt_case(frames: int = 40, cache_dir: str | None = None) -> dict:
    """The 39 m MKID pyramid of ``conf/elt_xao_mkid.yaml``: set-up, calibration, loop.

    Calibration (2 x modes noiseless frames) is most of a first run; with ``cache_dir``
    a calibration made before is read back (``setup_s`` then shows it).
    """
    from soapy_pwfs.runtime.cache import default_cache_dir

    out = loop_case(
        shipped_path("elt_xao_mkid"),
        frames,
        label="elt_xao_mkid",
        cache_dir=str(cache_dir or default_cache_dir()),
        overhead_rounds=3,
        overhead_frames=5,
    )
    return {**out, "case": "elt"}


def loop_overhead(sim: Simulation, rounds: int = 5, frames: int = 20) -> dict:
    """Closed-loop frame against its WFS frame (the optics alone), interleaved.

    Each round runs ``frames`` loop frames, then times ``frames`` noiseless optics
    calls on the same sensor; the ratio of each round compares two numbers taken
    within seconds of each other, so a machine shared with other work moves both.

    Returns
    -------
    dict
        ``loop_frame_ms`` and ``loop_wfs_frame_ms`` (medians over rounds),
        ``loop_over_wfs`` (median of the rounds' ratios) and ``loop_over_wfs_rounds``.
    """
    pyramid = sim.components.optics
    opd = sim.components.atmosphere.opd_nm()
    loop_ms, wfs_ms = [], []
    for _ in range(rounds):
        loop_ms.append(1e3 * sim.run(frames=frames).seconds_per_frame)
        with single_threaded_blas():  # as inside the loop
            wfs_ms.append(float(np.median(repeat_ms(lambda: pyramid.intensity(opd), frames))))
    ratios = [a / b for a, b in zip(loop_ms, wfs_ms, strict=True)]
    return {
        "loop_frame_ms": float(np.median(loop_ms)),
        "loop_wfs_frame_ms": float(np.median(wfs_ms)),
        "loop_over_wfs": float(np.median(ratios)),
        "loop_over_wfs_rounds": [round(r, 3) for r in ratios],
    }


#: (modes, window frames) of the modal gain optimiser's update cost (issue 19).
GAIN_UPDATE_CASES = ((500, 500), (500, 1000), (2000, 500), (2000, 1000))
#: Loop frame at 160 phase px that the update's cost is compared with (issue 19).
NOMINAL_FRAME_S = 0.050


def optimizer_update_cost(
    n_modes: int = 500, window_frames: int = 500, repeats: int = 5, seed: int = 0
) -> dict:
    """Cost of one :class:`~soapy_pwfs.control.modal_gains.ModalGainOptimizer` update.

    The optimiser is fed ``window_frames`` frames of synthetic telemetry (turbulence-
    like POL plus white noise, one update due at the last), then its update is timed
    (minimum and median of ``repeats``; the per-frame ``observe`` too). The update
    covers ``window_frames`` loop frames: ``fraction_of_covered_frames`` is its cost over
    theirs at ``NOMINAL_FRAME_S`` (issue 19 asks <= 0.05) and ``over_observe_frames``
    the same against the measured cost of observing them (a reference from this
    process, free of the machine's load).
    """
    from soapy_pwfs.control.modal_gains import ModalGainOptimizer
    from soapy_pwfs.control.synthetic_loop import ar1_sequences

    rng = np.random.default_rng(seed)
    pol = ar1_sequences(rng, window_frames, n_modes, 0.99, np.linspace(3.0, 0.3, n_modes))
    commands = pol - 0.2 * rng.standard_normal(pol.shape)
    measured = pol - commands
    optimizer = ModalGainOptimizer(
        n_modes, bootstrap_frames=window_frames, update_frames=window_frames, settle_frames=0
    )
    t0 = time.perf_counter()
    for k in range(window_frames - 1):
        optimizer.observe(k, measured[k], commands[k])
    observe_s = (time.perf_counter() - t0) / (window_frames - 1)
    optimizer.observe(window_frames - 1, measured[-1], commands[-1])
    times = repeat_ms(lambda: optimizer.update(window_frames - 1), repeats)
    best_s = min(times) / 1e3
    return {
        "case": "modal_gain_update",
        "n_modes": n_modes,
        "window_frames": window_frames,
        "update_ms": min(times),
        "update_ms_median": float(np.median(times)),
        "observe_us_per_frame": 1e6 * observe_s,
        "fraction_of_covered_frames": best_s / (window_frames * NOMINAL_FRAME_S),
        "over_observe_frames": best_s / (window_frames * observe_s),
    }


def gain_probe_cost(config_path: str, frames: int = 20, repeats: int = 5) -> dict:
    """The optical-gain probe of ``control.modal_gains: optimized`` against a loop frame.

    One process, the same simulation: the probe's push-pull around a residual (minimum
    of ``repeats``) and the closed loop's seconds per frame (``frames`` frames). The
    update of the gains costs the probe plus the optimiser (``optimizer_update_cost``);
    ``fraction_of_covered_frames`` is the probe's share of the ``gain_update_frames``
    frames an update covers (issue 19 asks the whole update <= 0.05).
    """
    from soapy_pwfs.loop.gain_control import OpticalGainProbe

    with tempfile.TemporaryDirectory() as cache:
        config = load_config(config_path, {"loop.frames": frames, "loop.burn_in_frames": 5})
        sim = Simulation(config, cache_dir=Path(cache))
        sim.run(frames=5)
        loop_s = sim.run().seconds_per_frame
        residual = sim.components.atmosphere.opd_nm()
        probe = OpticalGainProbe(sim.components)
        with single_threaded_blas():
            times = repeat_ms(lambda: probe.measure(residual), repeats)
    update_frames = config.control.gain_update_frames
    return {
        "case": "modal_gain_probe",
        "config": config_path,
        "probed_modes": len(probe.modes),
        "probe_ms": min(times),
        "loop_frame_ms": 1e3 * loop_s,
        "probe_over_loop_frames": min(times) / (1e3 * loop_s),
        "update_frames": update_frames,
        "fraction_of_covered_frames": min(times) / (1e3 * loop_s * update_frames),
    }
