"""Convergence of a broadband pyramid in the number of wavelength samples per band.

A band of fractional width ``f`` around ``lambda_c`` is sensed with ``K`` samples
(:class:`~soapy_pwfs.optics.spectral.SpectralSampling`, flat photon spectrum per nm).
For each ``K`` this measures, noiselessly, on the paper's optics (8 m, 40 px pupils,
0.08" modulation):

* the modal sensitivity curve ``s_j`` (RMS push-pull slope per nm, Noll 2..j_max):
  the interaction-matrix diagonal in the Zernike basis, what a reconstructor inverts;
* the slopes of a large aberration (a Kolmogorov-weighted Zernike mix, ``rms_nm``),
  where the pyramid is non-linear;
* the tilt response (mean x slope against a tip in lambda/D at the band centre).

and their relative distance from a reference with many samples
(``benchmarks/broadband_convergence.py``, docs/broadband.md).
"""

from __future__ import annotations

import numpy as np

from soapy_pwfs.analysis.convergence import PAPER_OPTICS, zernike_modes
from soapy_pwfs.optics.fft import FFTBackend
from soapy_pwfs.optics.geometry import circular_pupil, make_geometry
from soapy_pwfs.optics.polychromatic import PolychromaticPyramid
from soapy_pwfs.optics.slopes import SlopeComputer
from soapy_pwfs.optics.spectral import SampleRule, SpectralSampling

#: Tip amplitudes of the tilt response, lambda/D at the band centre.
TILTS_LAMBDA_OVER_D = (0.5, 1.0, 1.5)


def broadband_response(
    centre_nm: float,
    fractional_width: float,
    n_samples: int,
    rule: SampleRule = "midpoint",
    modulation_arcsec: float = 0.08,
    oversampling: int = 2,
    j_max: int = 60,
    pushpull_nm: float = 5.0,
    rms_nm: float = 150.0,
    seed: int = 0,
    backend: FFTBackend | None = None,
) -> dict:
    """Noiseless responses of one band sensed with ``n_samples`` wavelength samples.

    Parameters
    ----------
    centre_nm : float
        Band centre [nm].
    fractional_width : float
        Band full width / centre [dimensionless], in (0, 2).
    n_samples : int
        Wavelength samples in the band (>= 1).
    rule : {"midpoint", "gauss_legendre"}
        Placement of the samples.
    modulation_arcsec : float
        Modulation radius on sky [arcsec].
    oversampling : int
        Phase px per detector px (40 x this phase px across the pupil).
    j_max : int
        Last Noll index of the sensitivity curve.
    pushpull_nm : float
        Push-pull amplitude [nm RMS].
    rms_nm : float
        RMS of the large aberration [nm].
    seed : int
        Seed of the aberration's Zernike amplitudes.
    backend : FFTBackend, optional
        FFT backend (default single precision, all cores).

    Returns
    -------
    dict
        ``s`` (sensitivity per Noll 2..j_max, slope RMS per nm), ``slopes_large``
        (slope vector of the aberration), ``tilt_response``, ``points`` (modulation
        points of all samples) and the inputs.
    """
    o = PAPER_OPTICS
    geometry = make_geometry(o["detector_pupil_px"], oversampling, o["pupil_separation_px"])
    n = geometry.n_phase
    pupil = circular_pupil(n, o["central_obstruction"])
    width = fractional_width * centre_nm
    sampling = SpectralSampling.from_bands([centre_nm], [width], n_samples, rule)
    pyramid = PolychromaticPyramid(
        [centre_nm],
        o["diameter_m"],
        modulation_arcsec,
        geometry,
        pupil=pupil,
        backend=backend if backend is not None else FFTBackend("single"),
        spectral_sampling=sampling,
    )
    valid = circular_pupil(o["detector_pupil_px"], o["central_obstruction"], "grey", 64) >= 0.5
    slopes = SlopeComputer(geometry, valid)
    slopes.set_reference(pyramid.intensity(np.zeros((n, n))))

    modes = zernike_modes(j_max, n, pupil)
    rng = np.random.default_rng(seed)
    # Kolmogorov-like amplitudes: variance ~ (radial order)^(-11/3) per mode.
    order = np.floor((np.sqrt(8 * np.arange(2, j_max + 1) - 7) - 1) / 2)
    amplitude = rng.standard_normal(len(modes)) * order ** (-11 / 6)
    large = np.tensordot(amplitude, modes, axes=1)
    large *= rms_nm / np.sqrt(np.mean(large[pupil > 0.5] ** 2))
    x = (np.arange(n) + 0.5 - n / 2) / n
    tilts = np.array([t * centre_nm * x[None, :] * np.ones((n, 1)) for t in TILTS_LAMBDA_OVER_D])
    stack = np.concatenate([pushpull_nm * modes, -pushpull_nm * modes, large[None], tilts])
    s = slopes(pyramid.intensities(stack))[:, 0]  # the one band
    m = len(modes)
    diff = (s[:m] - s[m : 2 * m]) / (2 * pushpull_nm)
    half = slopes.n_slopes // 2
    return {
        "centre_nm": centre_nm,
        "fractional_width": fractional_width,
        "n_samples": n_samples,
        "rule": rule,
        "phase_px": n,
        "points": int(pyramid.n_modulation_points.sum()),
        "s": np.sqrt(np.mean(diff**2, axis=1)).tolist(),
        "slopes_large": s[2 * m].tolist(),
        "tilt_response": s[2 * m + 1 :, :half].mean(axis=1).tolist(),
    }


def distance(result: dict, reference: dict) -> dict:
    """Relative distance of a response from a reference response.

    Returns
    -------
    dict
        ``s_median`` / ``s_max``: median and largest ``|s_j / s_j,ref - 1|``;
        ``slopes_large``: ``|S - S_ref| / |S_ref|`` of the aberration's slopes;
        ``tilt_max``: largest relative change of the tilt response.
    """
    s = np.asarray(result["s"]) / np.asarray(reference["s"]) - 1.0
    a, b = np.asarray(result["slopes_large"]), np.asarray(reference["slopes_large"])
    t = np.asarray(result["tilt_response"]) / np.asarray(reference["tilt_response"]) - 1.0
    return {
        "s_median": float(np.median(np.abs(s))),
        "s_max": float(np.abs(s).max()),
        "slopes_large": float(np.linalg.norm(a - b) / np.linalg.norm(b)),
        "tilt_max": float(np.abs(t).max()),
    }
