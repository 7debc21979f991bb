"""The interaction matrix in cached chunks: the same columns, and an interrupted
calibration resumes from its last finished chunk."""

from __future__ import annotations

import numpy as np
import pytest

from soapy_pwfs.assembly import build, config_from_dict
from soapy_pwfs.loop import Simulation
from soapy_pwfs.runtime.cache import DiskCache
from tests.helpers import small


@pytest.fixture(scope="module")
def components(tmp_path_factory):
    config = config_from_dict(small(dm={"n_modes": 40}))
    return Simulation(config, cache_dir=tmp_path_factory.mktemp("cache")).components


def three_chunks(n_modes, size=16):
    return [(0, 16), (16, 32), (32, n_modes)]


def test_chunks_cover_the_modes_and_start_on_a_batch():
    assert build.calibration_chunks(150, 64) == [(0, 64), (64, 128), (128, 150)]
    assert build.CALIBRATION_CHUNK_MODES % 16 == 0


def test_a_chunked_calibration_is_the_whole_one_bit_for_bit(components, tmp_path, monkeypatch):
    c = components
    whole = c.sensor.interaction_matrix(c.dm.opd_nm, c.dm.n_modes, c.config.control.pushpull_nm)
    monkeypatch.setattr(build, "CALIBRATION_CHUNK_MODES", 16)
    monkeypatch.setattr(
        build, "calibration_chunks", lambda n, size=16: [(0, 16), (16, 32), (32, n)]
    )
    chunked = build.calibrate(c.plan, c.sensor, c.dm, DiskCache(tmp_path))
    np.testing.assert_array_equal(chunked, whole)
    np.testing.assert_array_equal(chunked, c.interaction)
    # stored whole, the parts are removed
    assert [p.name.split("_")[0] for p in tmp_path.glob("*.npz")] == ["interaction"]


def test_an_interrupted_calibration_resumes_from_its_chunks(components, tmp_path, monkeypatch):
    c = components
    monkeypatch.setattr(
        build, "calibration_chunks", lambda n, size=16: [(0, 16), (16, 32), (32, n)]
    )
    measured = []
    original = type(c.sensor).interaction_matrix

    def stopping(self, *args, modes=None, **kwargs):
        if modes[0] == 32 and not measured.count("stopped"):
            measured.append("stopped")
            raise KeyboardInterrupt  # the user's Ctrl-C during the third chunk
        measured.append(modes)
        return original(self, *args, modes=modes, **kwargs)

    monkeypatch.setattr(type(c.sensor), "interaction_matrix", stopping)
    cache = DiskCache(tmp_path)
    with pytest.raises(KeyboardInterrupt):
        build.calibrate(c.plan, c.sensor, c.dm, cache)
    assert len(list(tmp_path.glob("interaction_part_*.npz"))) == 2
    again = build.calibrate(c.plan, c.sensor, c.dm, cache)
    assert measured == [(0, 16), (16, 32), "stopped", (32, 40)]  # only the third re-measured
    np.testing.assert_array_equal(again, c.interaction)


@pytest.mark.slow
@pytest.mark.parametrize("scheduler", ["serial", "processes"])
def test_a_calibration_spread_over_workers_is_the_one_a_run_makes(
    components, tmp_path, monkeypatch, scheduler
):
    """Each chunk measured by a worker that rebuilds the sensor from the configuration:
    the assembled matrix is the run's bit for bit, and a run then reads it."""
    from soapy_pwfs.assembly.calibration_tasks import missing_chunks, spread_calibration

    config = components.config
    cache = DiskCache(tmp_path)
    assert missing_chunks(config, cache) == build.calibration_chunks(config.dm.n_modes)
    lines = []
    spread = spread_calibration(config, scheduler, cache_dir=tmp_path, report=lines.append)
    np.testing.assert_array_equal(spread, components.interaction)
    assert missing_chunks(config, cache) == [] and "stored" in lines[-1]
    built = Simulation(config, cache_dir=tmp_path).components
    assert built.timings_s["interaction_matrix_s"] < 0.5  # read, not measured
    np.testing.assert_array_equal(built.interaction, components.interaction)


@pytest.mark.slow
def test_the_calibrate_command_refuses_a_bad_scheduler_before_measuring(tmp_path):
    import subprocess
    import sys

    out = subprocess.run(
        [
            sys.executable,
            "-m",
            "soapy_pwfs",
            "calibrate",
            "pwfs_1700",
            "--scheduler",
            "tcp://nohost",
        ],
        capture_output=True,
        text=True,
        timeout=120,
        env={"SOAPY_PWFS_CACHE": str(tmp_path), "PATH": "/usr/bin:/bin"},
    )
    assert out.returncode == 2 and "--scheduler" in out.stderr and "Traceback" not in out.stderr
    assert not list(tmp_path.glob("interaction*"))


def _chunk_that_never_ends(data, lo, hi, cache):
    """A calibration task for the pool test: the first returns, the others hang."""
    import time

    if lo == 0:
        return lo, hi, None
    time.sleep(120)
    return lo, hi, None


def test_a_stopped_process_calibration_stops_its_workers(monkeypatch):
    """Ctrl-C / SIGTERM while the pool computes: the command ends at once and no worker
    goes on computing (before: the pool's exit waited for the running chunks)."""
    import multiprocessing
    import time

    from soapy_pwfs.assembly import calibration_tasks

    monkeypatch.setattr(calibration_tasks, "calibration_task", _chunk_that_never_ends)

    def store(lo, hi, columns):
        raise KeyboardInterrupt  # the signal arrives while the first chunk is stored

    start = time.monotonic()
    with pytest.raises(KeyboardInterrupt):
        calibration_tasks._run_tasks("processes", None, [(0, 1), (1, 2), (2, 3)], None, store)
    assert time.monotonic() - start < 60
    # reaped at once (a worker that ignored SIGTERM was killed), none left computing
    assert multiprocessing.active_children() == []
