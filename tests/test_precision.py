"""Runs that stop when their answer is known: the batch-means error and the rule.

The error is checked against the closed form of an AR(1) series (the variance of the
mean of a correlated series), and the rule on a small closed loop: a loose target
stops it early with its error at or below the target, a target it cannot reach runs
every frame, and without a target nothing changes.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from soapy_pwfs.assembly import config_from_dict
from soapy_pwfs.loop import Simulation
from soapy_pwfs.loop.precision import (
    MIN_BATCHES,
    BatchError,
    batch_means_error,
    paired_standard_error,
)
from tests.helpers import small


def ar1(rng: np.random.Generator, n: int, phi: float, sigma: float = 1.0) -> np.ndarray:
    """An AR(1) series of unit marginal variance times ``sigma``."""
    e = rng.normal(0.0, sigma * math.sqrt(1 - phi**2), n)
    x = np.empty(n)
    x[0] = rng.normal(0.0, sigma)
    for i in range(1, n):
        x[i] = phi * x[i - 1] + e[i]
    return x


def test_batch_means_match_the_closed_form_of_a_correlated_mean():
    """AR(1), phi = 0.9 (correlation time 19 samples): the batch-means error of the
    series mean is sigma / sqrt(n) sqrt((1 + phi) / (1 - phi)); the naive error
    (every sample a batch) is sqrt(19) = 4.4 times too small."""
    rng = np.random.default_rng(7)
    phi, n, batch = 0.9, 40_000, 400
    closed = 1.0 / math.sqrt(n) * math.sqrt((1 + phi) / (1 - phi))
    estimates, naive = [], []
    for _ in range(20):
        x = ar1(rng, n, phi)
        estimates.append(batch_means_error(x.reshape(-1, batch).mean(axis=1)).standard_error)
        naive.append(np.std(x, ddof=1) / math.sqrt(n))
    assert np.median(estimates) == pytest.approx(closed, rel=0.1)
    assert np.median(naive) == pytest.approx(closed / math.sqrt((1 + phi) / (1 - phi)), rel=0.1)


def test_the_error_covers_the_truth_as_a_standard_error_should():
    """Over 400 series the mean lies within one batch-means error of 0 about 68 % of
    the time (a biased error would cover far less or far more)."""
    rng = np.random.default_rng(11)
    inside = 0
    trials = 400
    for _ in range(trials):
        x = ar1(rng, 4_000, 0.8)
        err = batch_means_error(x.reshape(20, -1).mean(axis=1))
        inside += abs(err.mean) <= err.standard_error
    assert 0.58 <= inside / trials <= 0.78


def test_batches_that_are_too_short_do_not_stop_a_run():
    """Batches of 5 samples of phi = 0.99: strongly correlated batch means (lag-1 near
    1) never settle, whatever the error says; long enough and many enough batches do."""
    rng = np.random.default_rng(3)
    x = ar1(rng, 200, 0.99)
    short = batch_means_error(x.reshape(-1, 5).mean(axis=1))
    assert short.lag1 > 0.5 and not short.settles(10.0)
    few = BatchError(0.5, 1e-6, 0.0, MIN_BATCHES - 1)
    assert not few.settles(1e-3)
    assert BatchError(0.5, 1e-4, 0.1, MIN_BATCHES).settles(1e-3)


def test_a_paired_error_removes_the_shared_atmosphere():
    """Two runs over one atmosphere: each batch shares a large common part; the paired
    error of the difference is that of the small independent parts only."""
    rng = np.random.default_rng(5)
    common = rng.normal(0.8, 0.05, 40)
    a = common + rng.normal(0.0, 0.002, 40)
    b = common - 0.01 + rng.normal(0.0, 0.002, 40)
    paired = paired_standard_error(a, b)
    unpaired = math.hypot(batch_means_error(a).standard_error, batch_means_error(b).standard_error)
    assert paired.mean == pytest.approx(0.01, abs=0.002)
    assert paired.standard_error < unpaired / 10


def loop(**loop_keys):
    data = small(
        loop={"frames": 400, "burn_in_frames": 50, **loop_keys},
        numerics={"fft_planner": "estimate", "cache": False},
    )
    return Simulation(config_from_dict(data))


@pytest.mark.slow
def test_a_loose_target_stops_early_and_an_unreachable_one_runs_every_frame():
    sim = loop(strehl_precision=0.02, precision_batch_frames=20)
    result = sim.run()
    record = result.precision
    assert record["reached"] and len(result.strehl) < 400
    assert record["standard_error"] <= 0.02
    # it stopped at the first batch end where the rule settled
    batches = (len(result.strehl) - 50) // 20
    assert len(record["batch_strehls"]) == batches >= MIN_BATCHES
    # the batches' mean is close to the run's own long exposure
    assert record["batch_mean_strehl"] == pytest.approx(result.long_exposure_strehl, abs=0.03)

    result = loop(strehl_precision=1e-7, precision_batch_frames=20).run()
    assert not result.precision["reached"] and len(result.strehl) == 400


def test_without_a_target_the_run_is_what_it_was():
    """strehl_precision: 0 (the default) asks nothing: the same frames, the same Strehl,
    no precision record (and the key at its default leaves fingerprints alone)."""
    from soapy_pwfs.config.loader import fingerprint_dict

    frames = {"frames": 60, "burn_in_frames": 10}
    plain = loop(**frames).run()
    zero = loop(**frames, strehl_precision=0.0).run()
    assert plain.precision is None and zero.precision is None
    np.testing.assert_array_equal(plain.strehl, zero.strehl)
    a = fingerprint_dict(config_from_dict(small(loop=frames)))
    b = fingerprint_dict(config_from_dict(small(loop={**frames, "strehl_precision": 0.0})))
    assert a == b
    c = fingerprint_dict(config_from_dict(small(loop={**frames, "strehl_precision": 0.01})))
    assert c != a


def test_the_default_batch_is_the_turbulences_crossing_time():
    """D / the fastest layer's wind speed, in frames: 8 m at 10 m/s and 1 kHz is 800
    (batches much shorter than that underestimate the error: docs/precision.md)."""
    from soapy_pwfs.loop.precision import crossing_frames

    assert crossing_frames(8.0, [10.0], 1000.0) == 800
    assert crossing_frames(8.0, [5.0, 20.0], 1000.0) == 400  # the fastest layer
    assert crossing_frames(39.0, [10.0], 500.0) == 1950
    assert crossing_frames(8.0, [0.0], 1000.0) == 100  # still air: no crossing
