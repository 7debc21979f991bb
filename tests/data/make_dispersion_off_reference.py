"""Write tests/data/dispersion_off_reference.npz from a checkout WITHOUT the dispersion model.

Run it against the code before issue 11 (commit 9194fe0) so the test compares today's
results with the unmodified code path::

    mkdir /tmp/base && git archive 9194fe0 | tar -x -C /tmp/base
    PYTHONPATH=/tmp/base python tests/data/make_dispersion_off_reference.py \
        tests/data/dispersion_off_reference.npz

Deterministic set-up: numpy FFTs for the optics, FFTW 'estimate' plans for the loop.
"""

from __future__ import annotations

import sys

import numpy as np


def interaction_digest(matrix: np.ndarray) -> np.ndarray:
    """SHA-256 of the matrix bytes, as 32 uint8."""
    import hashlib

    digest = hashlib.sha256(np.ascontiguousarray(matrix).tobytes()).digest()
    return np.frombuffer(digest, dtype=np.uint8)


def reference_arrays() -> dict[str, np.ndarray]:
    """Images, slopes and a short closed loop computed on the dispersion-free path.

    FFTW may use wisdom accumulated by earlier (measured) plans even for 'estimate'
    plans, so the loop runs with a fresh, empty cache and no wisdom in memory; the
    atmosphere's shared extrusion matrices are rebuilt too (their last bits depend on
    the BLAS threads of whoever built them first in the process).
    """
    import os
    import tempfile

    from soapy_pwfs.physics import atmosphere

    atmosphere._screen_template.cache_clear()

    try:
        import pyfftw

        pyfftw.forget_wisdom()
    except ImportError:  # pragma: no cover - the numpy fallback has no plans
        pass
    old = os.environ.get("SOAPY_PWFS_CACHE")
    with tempfile.TemporaryDirectory() as tmp:
        os.environ["SOAPY_PWFS_CACHE"] = tmp
        try:
            return _reference_arrays()
        finally:
            if old is None:
                os.environ.pop("SOAPY_PWFS_CACHE", None)
            else:
                os.environ["SOAPY_PWFS_CACHE"] = old


def _reference_arrays() -> dict[str, np.ndarray]:
    from soapy_pwfs.assembly import config_from_dict
    from soapy_pwfs.loop import Simulation
    from soapy_pwfs.optics.fft import FFTBackend
    from soapy_pwfs.optics.geometry import make_geometry
    from soapy_pwfs.optics.polychromatic import PolychromaticPyramid

    out = {}
    geometry = make_geometry(16, 2, 4)
    rng = np.random.default_rng(7)
    opd = rng.normal(0.0, 60.0, (2, geometry.n_phase, geometry.n_phase))
    for method in ("separable", "shifted_mask", "direct"):
        pyr = PolychromaticPyramid(
            [900.0, 1700.0],
            2.0,
            0.3,
            geometry,
            backend=FFTBackend("double", threads=1, use_pyfftw=False),
            method=method,
            kernels="numpy",
        )
        out[f"images_{method}"] = pyr.intensities(opd)
    config = config_from_dict(
        {
            "telescope": {"diameter_m": 2.0, "central_obstruction": 0.14},
            "atmosphere": {"layers": [{"fraction": 1.0, "wind_speed_m_s": 5.0}]},
            "wfs": {
                "wavelengths_nm": [900.0, 1700.0],
                "detector_pupil_px": 16,
                "oversampling": 2,
                "modulation_arcsec": 0.3,
            },
            "dm": {"n_modes": 30},
            "photometry": {"magnitude": 8.0},
            "control": {"scheme": "combined"},
            "loop": {"frames": 25, "burn_in_frames": 5},
            "numerics": {"fft_planner": "estimate", "threads": 1, "cache": False},
            "output": {"save_modal_telemetry": False},
        }
    )
    sim = Simulation(config)
    # A digest keeps the file small; bit-identity is what is checked.
    out["interaction_sha256"] = interaction_digest(sim.components.interaction)
    result = sim.run()
    out["loop_residual_rms_nm"] = result.residual_rms_nm
    out["loop_strehl"] = result.strehl
    out["loop_last_frames"] = result.last_frames
    return out


if __name__ == "__main__":
    np.savez_compressed(sys.argv[1], **reference_arrays())
