"""Same seed, same answer (issue 22, family 3).

``numerics.fft_planner: estimate`` must give the same numbers to the bit whatever the
cache holds: FFTW_ESTIMATE takes a measured plan from wisdom when it has one, so an
estimate run in a cache filled by measure runs used to get the measure run's numbers.
``measure`` (the default) times algorithms, so two fresh caches may pick different ones;
its results agree within the tolerance stated in docs/reliability.md.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from soapy_pwfs.config import config_from_dict
from soapy_pwfs.loop import Simulation
from tests.helpers import small

ROOT = Path(__file__).resolve().parents[1]

#: A closed loop on the small configuration, its telemetry hashed (one line out).
_RUN = """
import hashlib, sys
import numpy as np

from soapy_pwfs.config import config_from_dict
from soapy_pwfs.loop import Simulation
from tests.helpers import small
planner, cache = sys.argv[1], sys.argv[2] == "cache"
numerics = {"fft_planner": planner, "cache": cache}
config = config_from_dict(small(loop={"frames": 60, "burn_in_frames": 10}, numerics=numerics))
result = Simulation(config).run()
print(hashlib.sha256(result.strehl.tobytes() + result.residual_rms_nm.tobytes()).hexdigest())
"""


def _run(cache_dir: Path, planner: str, cache: bool = False) -> str:
    """Telemetry hash of a fresh process whose cache folder is ``cache_dir``."""
    env = {**os.environ, "SOAPY_PWFS_CACHE": str(cache_dir)}
    args = [sys.executable, "-c", _RUN, planner, "cache" if cache else "no-cache"]
    done = subprocess.run(args, cwd=ROOT, env=env, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    return done.stdout.strip().splitlines()[-1]


@pytest.mark.slow
def test_estimate_ignores_the_wisdom_measure_runs_left_in_the_cache(tmp_path):
    fresh = _run(tmp_path / "fresh", "estimate")
    used = tmp_path / "used"
    _run(used, "measure")  # fills the cache folder with FFTW_MEASURE wisdom
    assert any(used.glob("fftw_wisdom_*.bin"))
    assert _run(used, "estimate") == fresh  # bit for bit
    assert not any((tmp_path / "fresh").glob("fftw_wisdom_*.bin"))  # estimate wrote none


@pytest.mark.slow
def test_estimate_ignores_an_interaction_matrix_measure_runs_cached(tmp_path):
    fresh = _run(tmp_path / "fresh", "estimate", cache=True)
    used = tmp_path / "used"
    _run(used, "measure", cache=True)  # caches the KL basis and the interaction matrix
    assert _run(used, "estimate", cache=True) == fresh


#: Long-exposure Strehl on the small configuration agrees within this between FFT
#: algorithms (docs/reliability.md: 1.6e-4 measured between four fresh caches).
SMALL_STREHL_TOLERANCE = 1e-3


def test_other_fft_algorithms_move_the_strehl_only_within_the_stated_tolerance():
    import pyfftw

    strehl = {}
    for planner in ("estimate", "measure"):
        pyfftw.forget_wisdom()  # measure plans from scratch
        config = config_from_dict(small(numerics={"fft_planner": planner, "cache": False}))
        result = Simulation(config).run()
        strehl[planner] = result.summary(config.loop.burn_in_frames)["long_exposure_strehl"]
    assert 0.85 < strehl["estimate"] < 0.95  # the loop closes (physics, not just equal)
    assert abs(strehl["measure"] - strehl["estimate"]) < SMALL_STREHL_TOLERANCE, strehl


def test_the_kl_basis_is_the_same_made_fresh_read_back_or_uncached(tmp_path):
    """The basis is stored in float32; a run must not depend on whether it was just made
    (it used to keep float64 then), read from the cache, or never cached."""
    from soapy_pwfs.assembly.build import build_dm
    from soapy_pwfs.config import config_from_dict
    from soapy_pwfs.optics.geometry import circular_pupil
    from soapy_pwfs.runtime.cache import DiskCache
    from tests.helpers import small

    config = config_from_dict(small(dm={"n_modes": 30}))
    pupil = circular_pupil(32, config.telescope.central_obstruction)
    fresh = build_dm(config, pupil, DiskCache(tmp_path, True)).modes
    read_back = build_dm(config, pupil, DiskCache(tmp_path, True)).modes
    uncached = build_dm(config, pupil, DiskCache(tmp_path / "off", False)).modes
    np.testing.assert_array_equal(fresh, read_back)
    np.testing.assert_array_equal(fresh, uncached)
