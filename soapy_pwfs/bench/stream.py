"""The photon stream against the frame model (``soapy_pwfs bench --stream``)."""

from __future__ import annotations

import time
import tracemalloc

import numpy as np

from soapy_pwfs.assembly import load_plan
from soapy_pwfs.assembly.build import build_atmosphere, build_detector, build_optics, build_sensor
from soapy_pwfs.bench.cases import shipped_path
from soapy_pwfs.detectors.photon_stream import PhotonStream
from soapy_pwfs.optics.submodulation import SubModulatedPyramid
from soapy_pwfs.runtime.threads import single_threaded_blas
from soapy_pwfs.stream.builders import FixedExposureBuilder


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
        shipped_path("pwfs_1700"),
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
