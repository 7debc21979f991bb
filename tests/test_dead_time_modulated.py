"""Dead time in the frame model follows the modulation, checked against the photon stream."""

from __future__ import annotations

import numpy as np
import pytest

from soapy_pwfs.detectors.mkid import MKIDDetector
from soapy_pwfs.detectors.photon_stream import PhotonStream
from soapy_pwfs.optics import PolychromaticPyramid, make_geometry
from soapy_pwfs.optics.submodulation import SubModulatedPyramid, modulation_slices
from soapy_pwfs.physics.photometry import photons_per_frame

FRAME_S = 1e-3


@pytest.fixture(scope="module")
def paper_1700():
    """conf/pwfs_1700.yaml's optics: 8 m, 40 px pupils, 80 phase px, 0.08", 12 points."""
    geometry = make_geometry(40, 2, 4)
    pyramid = PolychromaticPyramid([1700.0], 8.0, 0.08, geometry, central_obstruction=0.14)
    flat = np.zeros((geometry.n_phase,) * 2)
    return pyramid, flat, (geometry.detector_size_px,) * 2


def _photons(magnitude: float) -> float:
    return float(
        photons_per_frame(
            magnitude, [1700.0], None, model="equal", diameter_m=8.0,
            central_obstruction=0.14, frame_time_s=FRAME_S,
        )[0]
    )  # fmt: skip


def _stream_loss(pyramid, flat, detector, photons, n_substeps, cycles, seed=1) -> float:
    sub = SubModulatedPyramid(pyramid, n_substeps)
    means = [sub.intensity(flat, s) * photons / n_substeps for s in range(n_substeps)]
    stream = PhotonStream(detector)
    rng = np.random.default_rng(seed)
    dt = FRAME_S / n_substeps
    detected = 0
    for j in range(cycles * n_substeps):
        for events in stream.slice_events(means[j % n_substeps], j * dt, dt, rng):
            detected += len(events)
    return 1.0 - detected / stream.photons_arrived


@pytest.mark.parametrize(("magnitude", "cycles"), [(6.0, 3), (8.0, 10), (10.0, 40)])
def test_frame_model_dead_time_matches_the_photon_stream(paper_1700, magnitude, cycles):
    pyramid, flat, shape = paper_1700
    detector = MKIDDetector(shape, [1700.0], FRAME_S, dead_time_us=10.0)
    photons = _photons(magnitude)
    slice_points, fraction = modulation_slices(pyramid.n_modulation_points)
    modulated = detector.expected_counts_modulated(
        pyramid.point_intensities(flat)[0] * photons,
        pyramid.propagator.band_of_point,
        slice_points,
        fraction,
    )
    frame_loss = 1.0 - modulated.sum() / photons
    # The reference: the stream with one modulation point per sub-step, the finest
    # time resolution of the optics.
    n_points = int(pyramid.n_modulation_points[0])
    stream_loss = _stream_loss(pyramid, flat, detector, photons, n_points, cycles)
    assert frame_loss == pytest.approx(stream_loss, abs=0.03)
    # The cycle-mean model it replaces under-counts the loss (31 % against 55 % at
    # magnitude 8): this test fails on it.
    cycle_mean = detector.expected_counts(pyramid.intensity(flat) * photons)
    cycle_mean_loss = 1.0 - cycle_mean.sum() / photons
    assert stream_loss - cycle_mean_loss > 0.09


def test_without_dead_time_the_modulated_frame_is_the_cycle_frame(paper_1700):
    pyramid, flat, shape = paper_1700
    rng = np.random.default_rng(2)
    opd = 80.0 * rng.standard_normal(flat.shape)
    detector = MKIDDetector(shape, [1700.0], FRAME_S, pixel_yield=0.9, dark_count_rate_hz=50.0)
    slice_points, fraction = modulation_slices(pyramid.n_modulation_points)
    modulated = detector.expected_counts_modulated(
        pyramid.point_intensities(opd)[0] * 1e5,
        pyramid.propagator.band_of_point,
        slice_points,
        fraction,
    )
    cycle = detector.expected_counts(pyramid.intensity(opd) * 1e5)
    # (single precision: points and the cycle are accumulated in float32)
    np.testing.assert_allclose(modulated, cycle, rtol=1e-6, atol=1e-9)


def test_two_bands_share_the_dead_time_of_their_pixel():
    # 500 + 1700 nm on one pixel grid: the loss acts on the total rate, whatever the
    # bands' point counts (40 and 12 points: 48 slices).
    geometry = make_geometry(16, 2, 4)
    pyramid = PolychromaticPyramid([500.0, 1700.0], 8.0, 0.08, geometry)
    flat = np.zeros((geometry.n_phase,) * 2)
    shape = (geometry.detector_size_px,) * 2
    slice_points, fraction = modulation_slices(pyramid.n_modulation_points)
    points = pyramid.point_intensities(flat)[0]
    channel = pyramid.propagator.band_of_point
    det = MKIDDetector(shape, [500.0, 1700.0], FRAME_S, dead_time_us=10.0)
    both = det.expected_counts_modulated(points * 2e4, channel, slice_points, fraction)
    # Each band alone loses less than beside the other (its pixels' rates add up).
    alone = []
    for b in range(2):
        single = points * 2e4 * (channel == b)[:, None, None]
        alone.append(det.expected_counts_modulated(single, channel, slice_points, fraction)[b])
    assert np.all(both[0].sum() < alone[0].sum()) and both[1].sum() < alone[1].sum()
    # The stream with 4 sub-steps (the finest both bands share) loses at least the
    # frame model's cycle-mean loss and no more than the point-by-point one.
    mean_frame = det.expected_counts(pyramid.intensity(flat) * 2e4).sum()
    stream = PhotonStream(det)
    sub = SubModulatedPyramid(pyramid, 4)
    rng = np.random.default_rng(3)
    detected = 0
    for j in range(40):
        mean = sub.intensity(flat, j % 4) * 2e4 / 4
        for events in stream.slice_events(mean, j * FRAME_S / 4, FRAME_S / 4, rng):
            detected += len(events)
    per_cycle = detected / 10
    assert both.sum() * 0.99 < per_cycle < mean_frame * 1.01


def _stream_frame(pyramid, opd, detector, photons, cycles, seed) -> np.ndarray:
    """Mean detected counts per pixel per frame of the exact photon stream."""
    n_points = int(pyramid.n_modulation_points[0])
    sub = SubModulatedPyramid(pyramid, n_points)
    means = [sub.intensity(opd, s) * photons / n_points for s in range(n_points)]
    stream = PhotonStream(detector)
    rng = np.random.default_rng(seed)
    dt = FRAME_S / n_points
    image = np.zeros(detector.shape)
    for j in range(cycles * n_points):
        for events in stream.slice_events(means[j % n_points], j * dt, dt, rng):
            np.add.at(image, (events["y"], events["x"]), 1)
    return image / cycles


def test_dead_time_compresses_the_slope_signal_as_the_photon_stream_does(paper_1700):
    """At magnitude 8 (1700 nm, 10 us) the push-pull response of a tilt falls to 0.25 of
    the dead-time-free one while the counts fall to 0.45: the bright part of the
    modulation cycle, which carries the signal, saturates (docs/detector_trade.md). The
    exact photon stream gives the frame model's response; the cycle-mean dead time it
    replaced gives the counts' ratio instead (1.4x the response), and fails here."""
    pyramid, flat, shape = paper_1700
    n = flat.shape[0]
    tilt = 150.0 * (np.arange(n) / n - 0.5)[None, :] * np.ones((n, 1))  # nm
    photons = _photons(8.0)
    dead = MKIDDetector(shape, [1700.0], FRAME_S, dead_time_us=10.0)
    ideal = MKIDDetector(shape, [1700.0], FRAME_S)
    slice_points, fraction = modulation_slices(pyramid.n_modulation_points)

    def frame_model(detector, opd):
        points = pyramid.point_intensities(opd)[0] * photons
        band = pyramid.propagator.band_of_point
        return detector.expected_counts_modulated(points, band, slice_points, fraction)[0]

    response = frame_model(dead, tilt) - frame_model(dead, -tilt)
    free = frame_model(ideal, tilt) - frame_model(ideal, -tilt)
    streamed = _stream_frame(pyramid, tilt, dead, photons, 60, 1)
    streamed -= _stream_frame(pyramid, -tilt, dead, photons, 60, 2)

    def amplitude(signal, reference):
        return float(np.sum(signal * reference) / np.sum(reference * reference))

    assert amplitude(streamed, response) == pytest.approx(1.0, abs=0.05)
    counts_ratio = frame_model(dead, tilt).sum() / frame_model(ideal, tilt).sum()
    assert amplitude(response, free) < counts_ratio - 0.15  # the signal falls faster
    cycle_mean = (
        dead.expected_counts(pyramid.intensity(tilt) * photons)[0]
        - dead.expected_counts(pyramid.intensity(-tilt) * photons)[0]
    )
    assert amplitude(cycle_mean, response) > 1.2
