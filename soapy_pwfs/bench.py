"""Speed and memory benchmarks (``soapy_pwfs bench``); never timed in unit tests.

Each case runs in its own subprocess so its peak memory (``ru_maxrss``) is its own and
the FFT plans and caches of one case do not help the next. Per case:

- ``wfs_frame_ms``: one noiseless modulated frame of every band (minimum of repeats,
  with ``wfs_frame_spread``, slowest / fastest repeat);
- ``fft_floor_ms``: the same batched inverse FFTs alone (same plan sizes, same run);
- ``ratio``: frame time / floor, and time per modulation point;
- ``peak_rss_mib``: peak resident memory of the case's process.

Each closed-loop case also reports ``loop_over_wfs``: its loop frame over its own WFS
frame (the optics alone), measured interleaved in one process (:func:`loop_overhead`),
the issue-9 figure (target <= 1.15 at 160 phase px).

Timings are checked before they are reported (:func:`checked_timings`): a set of
repeats whose slowest is more than ``MAX_SPREAD`` times its fastest, or a frame faster
than the FFTs it contains (the batched floor, or the separable path's own FFTs), says
the machine was disturbed, not how fast the code is. Such a measurement is repeated
(up to ``MAX_ATTEMPTS`` times); if it stays implausible the case is marked
``unreliable`` and left out of the summary.

The closed-loop case builds the paper's configuration with an empty cache (set-up
times) and runs frames (seconds per frame). With ``--peers`` the peer timing scripts in
``../shared/peers`` run in the same session, in their own virtual environment
(``.peers``), so their numbers and ours come from one machine state.
"""

from __future__ import annotations

import json
import os
import platform
import resource
import subprocess
import sys
import tempfile
import time
import tracemalloc
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

from soapy_pwfs.assembly import load_config, load_plan
from soapy_pwfs.assembly.build import build_atmosphere, build_detector, build_optics, build_sensor
from soapy_pwfs.cache import WisdomFile, atomic_write_text
from soapy_pwfs.detectors.mkid import PhotonStream
from soapy_pwfs.loop import Simulation
from soapy_pwfs.optics import PolychromaticPyramid, make_geometry
from soapy_pwfs.optics.fft import FFTBackend
from soapy_pwfs.optics.submodulation import SubModulatedPyramid
from soapy_pwfs.stream.builders import FixedExposureBuilder
from soapy_pwfs.threads import single_threaded_blas

Report = Callable[[str], None]

#: (detector pupil px, oversampling) of the sampling sweep: 80, 200 and 500 phase px.
SAMPLINGS = ((40, 2), (100, 2), (250, 2))
BAND_SETS = {1: (1700.0,), 2: (500.0, 1700.0), 5: (500.0, 800.0, 1100.0, 1400.0, 1700.0)}


#: Slowest / fastest repeat above which a set of repeats is not trusted.
MAX_SPREAD = 3.0
#: Measurements of a case before it is reported as unreliable.
MAX_ATTEMPTS = 4


def _shipped(name: str) -> str:
    """Path of a shipped configuration (installed with the package, in a wheel too)."""
    from soapy_pwfs.shipped import get_shipped

    return str(get_shipped(name).path)


def repeat_ms(func: Callable[[], object], repeats: int, clock=time.perf_counter) -> list[float]:
    """Milliseconds of ``repeats`` calls of ``func`` after one warm-up call."""
    func()
    times = []
    for _ in range(repeats):
        t0 = clock()
        func()
        times.append(1e3 * (clock() - t0))
    return times


def spread(times_ms: list[float]) -> float:
    """Slowest / fastest repeat (1 for perfectly steady timings)."""
    return max(times_ms) / max(min(times_ms), 1e-12)


def implausible(
    case_ms: list[float],
    floors_ms: dict[str, list[float]],
    contained: str | None,
    max_spread: float = MAX_SPREAD,
) -> str | None:
    """Why a measurement cannot be reported, or None when it is plausible.

    Parameters
    ----------
    case_ms : list of float
        Repeats of the case.
    floors_ms : dict
        Repeats of each floor timed beside it.
    contained : str, optional
        The floor whose work the case contains: the case cannot be faster than it.
    max_spread : float
        Largest accepted slowest / fastest ratio within one set of repeats.
    """
    for name, times in {"case": case_ms, **floors_ms}.items():
        if spread(times) > max_spread:
            return f"{name} repeats spread {spread(times):.1f}x > {max_spread:g}x"
    if contained is not None and min(case_ms) < min(floors_ms[contained]):
        return (
            f"case {min(case_ms):.3g} ms faster than the {contained} it contains "
            f"({min(floors_ms[contained]):.3g} ms)"
        )
    return None


def checked_timings(
    time_case: Callable[[], list[float]],
    time_floors: dict[str, Callable[[], list[float]]],
    contained: str | None = None,
    max_attempts: int = MAX_ATTEMPTS,
    max_spread: float = MAX_SPREAD,
    report: Report | None = None,
) -> dict:
    """Time a case and its floors, repeating while the result is implausible.

    Returns
    -------
    dict
        ``case`` and each floor: ``{"min_ms", "median_ms", "spread"}``; ``attempts``;
        ``unreliable``: None, or why the last attempt was still implausible.
    """
    report = report or (lambda line: None)
    for attempt in range(1, max_attempts + 1):
        case = time_case()
        floors = {name: timer() for name, timer in time_floors.items()}
        reason = implausible(case, floors, contained, max_spread)
        if reason is None:
            break
        report(f"  implausible timing ({reason}); measuring again ({attempt}/{max_attempts})")

    def stats(times: list[float]) -> dict:
        return {
            "min_ms": float(min(times)),
            "median_ms": float(np.median(times)),
            "spread": float(spread(times)),
        }

    return {
        "case": stats(case),
        **{name: stats(times) for name, times in floors.items()},
        "attempts": attempt,
        "unreliable": reason,
    }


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
        n_chunks = -(-n_items // per_chunk)
        inverse = backend.plan((per_chunk, geometry.fft_size, geometry.fft_size), forward=False)

        def floor() -> None:
            for _ in range(n_chunks):
                inverse.execute()

        floors = {"fft_floor": lambda: repeat_ms(floor, repeats)}
        separable = prop.method == "separable"
        if separable:
            floors["own_fft"] = lambda: _own_fft_times(prop, repeats)
        # The batched path runs the floor's transforms; the separable one its own.
        timing = checked_timings(
            lambda: repeat_ms(lambda: pyramid.intensity(opd), repeats),
            floors,
            contained="own_fft" if separable else "fft_floor",
        )
        frame_ms = timing["case"]["min_ms"]
        floor_ms = timing["fft_floor"]["min_ms"]
        own_fft_ms = timing["own_fft"]["min_ms"] if separable else None
        trusted = timing["unreliable"] is None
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
        "floor_transforms": n_chunks * per_chunk,
        "ms_per_point": frame_ms / n_items,
        "floor_ms_per_point": floor_ms / (n_chunks * per_chunk),
        "ratio_to_floor": frame_ms / floor_ms if trusted else None,
        "own_fft_ms": own_fft_ms,
        "ratio_to_own_fft": frame_ms / own_fft_ms if own_fft_ms and trusted else None,
        "wfs_frame_median_ms": timing["case"]["median_ms"],
        "wfs_frame_spread": timing["case"]["spread"],
        "fft_floor_spread": timing["fft_floor"]["spread"],
        "timing_attempts": timing["attempts"],
        "unreliable": timing["unreliable"],
        "setup_s": setup_s,
        "peak_rss_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
    }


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
    config_path: str, frames: int, overrides: dict | None = None, label: str | None = None
) -> dict:
    """Set-up times (empty cache) and seconds per closed-loop frame of a configuration
    (``overrides``: dotted keys, e.g. a single-band scheme of a two-band file)."""
    with tempfile.TemporaryDirectory() as cache:
        config = load_config(
            config_path,
            {**(overrides or {}), "loop.frames": frames, "loop.burn_in_frames": frames // 5},
        )
        t0 = time.perf_counter()
        sim = Simulation(config, cache_dir=Path(cache))
        build_s = time.perf_counter() - t0
        sim.run(frames=5)
        result = sim.run()
        overhead = loop_overhead(sim)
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
        "peak_rss_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
    }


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


def _subprocess_case(kind: str, payload: dict, report: Report) -> dict:
    code = (
        "import json,sys; from soapy_pwfs import bench; "
        f"print(json.dumps(bench.{kind}(**json.loads(sys.argv[1]))))"
    )
    out = subprocess.run(
        [sys.executable, "-c", code, json.dumps(payload)],
        capture_output=True,
        text=True,
        timeout=3600,
    )
    if out.returncode != 0:
        report(f"  case failed: {out.stderr.strip().splitlines()[-1:]}")
        return {"case": kind, "error": out.stderr[-2000:], **payload}
    return json.loads(out.stdout.strip().splitlines()[-1])


def _peer_cases(report: Report, oopao_phase_px: str = "80") -> list[dict]:
    root = Path(__file__).resolve().parents[1]
    python = root / ".peers" / "bin" / "python"
    scripts = root.parent / "shared" / "peers"
    results = []
    if not python.exists() or not scripts.exists():
        report("  peers: no .peers venv or ../shared/peers; skipped (see shared/peers/README.md)")
        return results
    for name in ("time_oopao.py", "time_specula.py", "time_hcipy.py"):
        report(f"  peer {name}")
        # OOPAO also at the campaign's 160 phase px (issue 9); the others at 80.
        res = oopao_phase_px if name == "time_oopao.py" else "80"
        env = {**os.environ, "RES": res, "NREP": "15"}
        out = subprocess.run(
            [str(python), str(scripts / name)],
            capture_output=True,
            text=True,
            env=env,
            timeout=1800,
        )
        for line in out.stdout.splitlines():
            line = line.strip()
            if line.startswith("{"):
                results.append({"case": "peer", **json.loads(line)})
    return results


def machine_info() -> dict:
    """What produced the numbers."""
    info = {
        "machine": platform.machine(),
        "processor": platform.processor(),
        "cpus": os.cpu_count(),
        "python": platform.python_version(),
    }
    try:
        with open("/proc/cpuinfo") as handle:
            for line in handle:
                if line.startswith("model name"):
                    info["cpu_model"] = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    return info


def summarise(cases: list[dict]) -> dict:
    """The figures the issues ask for, as ratios within this run."""
    wfs = [c for c in cases if c.get("case") == "wfs" and "error" not in c]
    summary: dict = {}
    unreliable = [c for c in wfs if c.get("unreliable")]
    if unreliable:  # measured again and still implausible: not reported as a figure
        summary["unreliable_cases"] = [
            {"phase_px": c["phase_px"], "points": c["points"], "why": c["unreliable"]}
            for c in unreliable
        ]
        wfs = [c for c in wfs if not c.get("unreliable")]
    paper = [c for c in wfs if c["phase_px"] == 80 and len(c["bands_nm"]) == 2]
    for c in paper:
        key = "paper_2band_" + "+".join(str(p) for p in c["points"]) + "_points"
        summary[key] = {
            "wfs_frame_ms": round(c["wfs_frame_ms"], 2),
            "ratio_to_fft_floor": round(c["ratio_to_floor"], 3),
            "ms_per_point": round(c["ms_per_point"], 4),
        }
    peers = [c for c in cases if c.get("case") == "peer"]
    ours = next((c for c in paper if c["points"] == [40, 16]), None) or (
        paper[0] if paper else None
    )
    if ours and peers:
        oopao = [
            p
            for p in peers
            if p.get("code") == "OOPAO"
            and p.get("points_choice") == "default"
            and p.get("phase_px", 80) == 80
        ]
        specula = [
            p for p in peers if p.get("code") == "SPECULA" and "PolyCrom" in str(p.get("object"))
        ]
        if oopao:
            both = sum(p.get("t_prop_ms", p.get("t_frame_ms", 0)) for p in oopao)
            summary["speedup_vs_oopao_both_bands"] = round(both / ours["wfs_frame_ms"], 2)
        if specula:
            summary["speedup_vs_specula_polycrom"] = round(
                min(p["t_frame_ms"] for p in specula) / ours["wfs_frame_ms"], 2
            )
    ours_160 = next((c for c in wfs if c["phase_px"] == 160 and len(c["bands_nm"]) == 2), None)
    oopao_160 = [
        p
        for p in peers
        if p.get("code") == "OOPAO"
        and p.get("points_choice") == "default"
        and p.get("phase_px") == 160
    ]
    if ours_160 and len(oopao_160) == 2:
        both = sum(p.get("t_prop_ms", p.get("t_frame_ms", 0)) for p in oopao_160)
        summary["speedup_vs_oopao_both_bands_160px"] = round(both / ours_160["wfs_frame_ms"], 2)
    scaling = sorted(
        (c for c in wfs if len(c["bands_nm"]) == 2 and c["points"] != [40, 16]),
        key=lambda c: c["phase_px"],
    )
    if len(scaling) > 1:
        base = scaling[0]
        summary["scaling_2band"] = [
            {
                "phase_px": c["phase_px"],
                "fft": c["fft_size"],
                "frame_ms": round(c["wfs_frame_ms"], 1),
                "relative": round(c["wfs_frame_ms"] / base["wfs_frame_ms"], 2),
                "n2logn_relative": round(
                    (c["fft_size"] ** 2 * np.log(c["fft_size"]))
                    / (base["fft_size"] ** 2 * np.log(base["fft_size"])),
                    2,
                ),
                "peak_rss_mib": round(c["peak_rss_mib"], 0),
            }
            for c in scaling
        ]
    updates = [c for c in cases if c.get("case") == "modal_gain_update" and "error" not in c]
    if updates:
        summary["modal_gain_update"] = [
            {
                "modes": c["n_modes"],
                "window_frames": c["window_frames"],
                "update_ms": round(c["update_ms"], 1),
                "fraction_of_covered_frames": round(c["fraction_of_covered_frames"], 4),
            }
            for c in updates
        ]
    for c in cases:
        if c.get("case") == "loop" and "error" not in c:
            name = c.get("label") or "+".join(f"{w:g}" for w in c["bands_nm"])
            summary["closed_loop_" + name] = {
                "seconds_per_frame": round(c["seconds_per_frame"], 4),
                "loop_over_wfs_frame": (
                    round(c["loop_over_wfs"], 3) if "loop_over_wfs" in c else None
                ),
                "interaction_matrix_s": round(c["setup_s"]["interaction_matrix_s"], 1),
                "kl_basis_s": round(c["setup_s"]["kl_basis_s"], 1),
                "strehl": round(c["long_exposure_strehl"], 3),
            }
    return summary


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


def run_benchmarks(
    config: str | None = None,
    quick: bool = False,
    out: str | Path = "benchmarks/results/bench.json",
    peers: bool = False,
    report: Report | None = None,
) -> dict:
    """Run the benchmark suite and write its JSON result."""
    report = report or (lambda line: None)
    repeats = 7 if quick else 15
    cases: list[dict] = []
    samplings = SAMPLINGS[:1] if quick else SAMPLINGS
    for n_det, k in samplings:
        for n_bands in (1, 2) if quick else (1, 2, 5):
            if n_det == 250 and n_bands == 5:
                continue  # minutes per frame and nothing new: cost is linear in points
            report(f"wfs: {n_det} px pupils, {n_bands} band(s)")
            reps = repeats if n_det <= 40 else max(3, repeats // 5)
            cases.append(
                _subprocess_case(
                    "wfs_case",
                    {
                        "detector_pupil_px": n_det,
                        "oversampling": k,
                        "wavelengths_nm": list(BAND_SETS[n_bands]),
                        "repeats": reps,
                    },
                    report,
                )
            )
    report("wfs: paper geometry, 16 + 40 points (the peers' counts)")
    cases.append(
        _subprocess_case(
            "wfs_case",
            {
                "detector_pupil_px": 40,
                "oversampling": 2,
                "wavelengths_nm": [500.0, 1700.0],
                "repeats": repeats,
                "points": [40, 16],
            },
            report,
        )
    )
    for path in [config] if config else [_shipped("pwfs_1700"), _shipped("mkid_500_1700")]:
        if quick and config is None and "mkid" not in path:
            continue
        report(f"closed loop: {path}")
        cases.append(
            _subprocess_case(
                "loop_case", {"config_path": path, "frames": 100 if quick else 300}, report
            )
        )
    if not quick and config is None:
        # The paper campaign's cases at 160 phase px (r0(500 nm) = 2.4 px): the optics
        # of one and two bands, and the single-500 loop with two-band optics (the
        # scheme only picks band 0) against one-band optics.
        for bands in ([500.0], [500.0, 1700.0]):
            report(f"wfs: 160 phase px, bands {bands}")
            cases.append(
                _subprocess_case(
                    "wfs_case",
                    {
                        "detector_pupil_px": 40,
                        "oversampling": 4,
                        "wavelengths_nm": bands,
                        "repeats": max(3, repeats // 3),
                    },
                    report,
                )
            )
        paper = _shipped("mkid_500_1700")
        for label, overrides in (
            ("single500_of_2bands_160px", {"control.scheme": "single", "control.band": 0}),
            (
                "single500_1band_160px",
                {
                    "control.scheme": "single",
                    "control.band": 0,
                    "wfs.wavelengths_nm": [500.0],
                    "wfs.bandwidths_nm": [50.0],
                },
            ),
        ):
            report(f"closed loop: {label}")
            cases.append(
                _subprocess_case(
                    "loop_case",
                    {"config_path": paper, "frames": 300, "overrides": overrides, "label": label},
                    report,
                )
            )
    for n_modes, window in GAIN_UPDATE_CASES[:1] if quick else GAIN_UPDATE_CASES:
        report(f"modal gain update: {n_modes} modes, {window}-frame window")
        cases.append(
            _subprocess_case(
                "optimizer_update_cost", {"n_modes": n_modes, "window_frames": window}, report
            )
        )
    report("modal gain probe: the paper's two-band sensor (160 phase px)")
    two_band = _shipped("mkid_500_1700")
    cases.append(_subprocess_case("gain_probe_cost", {"config_path": two_band}, report))
    if peers:
        cases += _peer_cases(report, "80" if quick else "80 160")
    result = {
        "machine": machine_info(),
        "quick": quick,
        "cases": cases,
        "summary": summarise(cases),
        "date": time.strftime("%Y-%m-%d %H:%M:%S"),
    }
    _write_result(Path(out), result, report)
    return result


def _write_result(out: Path, result: dict, report: Callable[[str], None]) -> None:
    """Write a benchmark result as JSON (atomically: an interrupted write leaves none)."""
    out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out, json.dumps(result, indent=1, default=str) + "\n")
    report(f"wrote {out}")


def stream_case(magnitude: float, n_substeps: int = 4, repeats: int = 5) -> dict:
    """Photon stream against the frame model, one process, interleaved (issue 12).

    The paper's single-band sensor (conf/pwfs_1700.yaml, 80 phase px, 12 points) with
    a 10 us dead time. Per WFS frame (one modulation cycle) both modes read the
    atmosphere, propagate the optics, detect and make slopes; the reconstructor and the
    science camera are the same in both and left out. Stream mode draws, dates,
    dead-times and bins every photon of ``n_substeps`` sub-steps. Peak memory is the
    peak of Python/NumPy allocations (tracemalloc) during one frame.
    """

    plan = load_plan(
        _shipped("pwfs_1700"),
        {"photometry.magnitude": magnitude, "detector.dead_time_us": 10.0},
    )
    config = plan.config
    _, pyramid = build_optics(plan)
    photons = plan.photons_per_band
    detector = build_detector(plan)
    sensor = build_sensor(plan, pyramid, detector)
    sub = SubModulatedPyramid(pyramid, n_substeps)
    stream = PhotonStream(detector)
    n = pyramid.geometry.n_phase
    cycle_s = 1.0 / config.loop.frame_rate_hz
    sub_s = cycle_s / n_substeps
    atm_frame = build_atmosphere(config, n, cycle_s)
    atm_sub = build_atmosphere(config, n, sub_s)
    builder = FixedExposureBuilder(detector.shape, 1, n_substeps, n_substeps, sub_s)
    rng = np.random.default_rng(0)
    state = {"j": 0, "detected": 0}

    def frame_mode() -> None:
        sensor.measure(atm_frame.next_opd_nm(), rng)

    def stream_mode() -> None:
        frame = None
        for s in range(n_substeps):
            j = state["j"]
            mean = sub.intensity(atm_sub.next_opd_nm(), s) * photons[:, None, None] / n_substeps
            for events in stream.slice_events(mean, j * sub_s, sub_s, rng):
                state["detected"] += len(events)
                builder.push(events)
            frame = builder.end_substep(j, (j + 1) * sub_s)
            state["j"] = j + 1
        sensor.slopes_from_frames(frame.counts)

    flat = np.zeros((n, n))
    flat_means = [
        sub.intensity(flat, s) * photons[:, None, None] / n_substeps for s in range(n_substeps)
    ]
    # The frame model's dead time acts on the cycle-mean rate of each pixel.
    model_detected = detector.expected_counts(sensor.photons(flat)).sum()

    def generate_and_bin() -> None:
        for mean in flat_means:
            j = state["j"]
            for events in stream.slice_events(mean, j * sub_s, sub_s, rng):
                state["detected"] += len(events)
                builder.push(events)
            builder.end_substep(j, (j + 1) * sub_s)
            state["j"] = j + 1

    def timed(func) -> tuple[float, float]:
        tracemalloc.start()
        tracemalloc.reset_peak()
        t0 = time.perf_counter()
        func()
        elapsed = time.perf_counter() - t0
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
        return elapsed, peak / 2**20

    with single_threaded_blas():
        frame_mode(), stream_mode(), generate_and_bin()  # plans, JIT
        rows: dict[str, list[tuple[float, float]]] = {"frame": [], "stream": [], "binning": []}
        for _ in range(repeats):
            rows["frame"].append(timed(frame_mode))
            rows["stream"].append(timed(stream_mode))
            before_arrived, before_detected = stream.photons_arrived, state["detected"]
            elapsed, peak = timed(generate_and_bin)
            rows["binning"].append((elapsed, peak))
        arrived = stream.photons_arrived - before_arrived
        detected = state["detected"] - before_detected

    def med(name: str, i: int) -> float:
        return float(np.median([r[i] for r in rows[name]]))

    return {
        "case": "stream",
        "magnitude": magnitude,
        "photons_per_frame": float(photons.sum()),
        "n_substeps": n_substeps,
        "dead_time_us": 10.0,
        "frame_mode_ms": 1e3 * med("frame", 0),
        "stream_mode_ms": 1e3 * med("stream", 0),
        "stream_over_frame_time": med("stream", 0) / med("frame", 0),
        "frame_mode_peak_mib": med("frame", 1),
        "stream_mode_peak_mib": med("stream", 1),
        "photons_arrived_per_s": arrived / med("binning", 0),
        "photons_detected_and_binned_per_s": detected / med("binning", 0),
        "binning_peak_mib": med("binning", 1),
        "chunk_photons": stream.chunk_photons,
        "dead_time_loss_fraction": 1.0 - detected / max(arrived, 1),
        "frame_model_dead_time_loss_fraction": 1.0 - float(model_detected / photons.sum()),
        "repeats": repeats,
    }


def run_stream_benchmark(
    out: str | Path = "benchmarks/results/bench_stream.json",
    report: Report | None = None,
    magnitudes=(6.0, 7.0, 8.0),
) -> dict:
    """The photon-stream case alone (``soapy_pwfs bench --stream``); writes its JSON."""
    report = report or (lambda line: None)
    cases = []
    for mag in magnitudes:
        report(f"stream: magnitude {mag:g}, stream vs frame mode")
        cases.append(_subprocess_case("stream_case", {"magnitude": mag}, report))
    result = {
        "machine": machine_info(),
        "cases": cases,
        "summary": {
            f"stream_mag{c['magnitude']:g}": {
                k: (round(v, 3) if isinstance(v, float) else v)
                for k, v in c.items()
                if k not in ("case", "magnitude")
            }
            for c in cases
            if "error" not in c
        },
        "date": time.strftime("%Y-%m-%d %H:%M:%S"),
    }
    _write_result(Path(out), result, report)
    return result
