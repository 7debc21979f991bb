"""Numerical convergence of the pyramid model: modal sensitivity and tilt response.

The *modal sensitivity* of Zernike mode j is the RMS over valid pixels of the noiseless
push-pull slope difference per nm of mode RMS,

    s_j = rms(S(+a Z_j) - S(-a Z_j)) / (2 a),

and the curve ``s_j / s_tip`` (Noll j = 2 ... j_max) is what a reconstructor inverts, so
it is the quantity whose convergence matters for a loop. The *tilt response* is the
mean x slope for a tip of ``t`` lambda/D (at the band's own wavelength), the quantity
that saturates at the modulation radius.

A :class:`Numerics` names one discretisation of the same continuous model (phase
sampling, focal sampling, modulation points, pupil edge, propagation method); the
functions here compute both quantities for it, so a study can refine one axis at a
time and measure the relative change (see ``benchmarks/convergence.py`` and
``docs/convergence.md``).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from soapy_pwfs.optics.fft import FFTBackend
from soapy_pwfs.optics.geometry import circular_pupil, make_geometry
from soapy_pwfs.optics.pyramid import Pyramid, modulation_radius_lambda_over_d
from soapy_pwfs.optics.slopes import SlopeComputer
from soapy_pwfs.runtime.cache import WisdomFile

#: The paper's sensor: 8 m, 14 % obstruction, 40 px pupils 4 px apart.
PAPER_OPTICS = {
    "diameter_m": 8.0,
    "central_obstruction": 0.14,
    "detector_pupil_px": 40,
    "pupil_separation_px": 4,
}

#: Documented distance of the shipped default numerics (80 phase px, 2.2 px per
#: lambda/D, 1 point per lambda/D, binary edge) from the converged ones (the `accuracy`
#: profile at the same phase sampling), Noll 3-120, 0.08" (docs/convergence.md):
#: largest relative change of the s_j/s_tip curve, of the tilt response and of s_tip.
DEFAULT_DISTANCE = {
    1700.0: {"curve_max": 0.10, "tilt_max": 0.05, "s_tip": 0.08},
    500.0: {"curve_max": 0.05, "tilt_max": 0.04, "s_tip": 0.02},
}

#: Tilts at which the response is sampled, lambda/D at the sensing wavelength.
TILTS_LAMBDA_OVER_D = (0.25, 0.5, 1.0, 1.5, 1.8)


@dataclass(frozen=True)
class Numerics:
    """One discretisation of the pyramid model.

    Attributes
    ----------
    oversampling : int
        Phase px per detector px (phase px across the pupil = 40 x this).
    focal_sampling : float or None
        Minimum focal samples per lambda/D (None: the geometric minimum, 2.2).
    point_spacing_lambda_over_d : float
        Largest spacing of modulation points along the circle, lambda/D (1: the
        package default).
    pupil_edge : {"binary", "grey"}
    method : {"separable", "direct"}
    precision : {"single", "double"}
    """

    oversampling: int = 2
    focal_sampling: float | None = None
    point_spacing_lambda_over_d: float = 1.0
    pupil_edge: str = "binary"
    method: str = "separable"
    precision: str = "single"

    def label(self) -> str:
        """Short unique name, e.g. ``k2_f2.2_p1_binary_separable``."""
        f = "min" if self.focal_sampling is None else f"{self.focal_sampling:g}"
        return (
            f"k{self.oversampling}_f{f}_p{self.point_spacing_lambda_over_d:g}_"
            f"{self.pupil_edge}_{self.method}_{self.precision}"
        )


def modulation_points_for_spacing(radius_lambda_over_d: float, spacing: float) -> int:
    """Points on the circle, a multiple of 4, with spacing <= ``spacing`` lambda/D."""
    if radius_lambda_over_d <= 0:
        return 1
    return 4 * max(1, math.ceil(2 * math.pi * radius_lambda_over_d / spacing / 4 - 1e-9))


def zernike_modes(j_max: int, n_phase: int, pupil: np.ndarray) -> np.ndarray:
    """Noll Zernikes 2..j_max on the phase grid, unit RMS over the pupil (binary support).

    The same continuous functions on every grid, normalised on the grid they are
    sampled on, so curves at different phase samplings compare like with like.
    """
    from aotools.functions.zernike import zernikeArray

    modes = zernikeArray(list(range(2, j_max + 1)), n_phase).astype(float)
    inside = pupil > 0.5
    modes -= modes[:, inside].mean(axis=1)[:, None, None]
    modes /= np.sqrt((modes[:, inside] ** 2).mean(axis=1))[:, None, None]
    return modes * inside


def sensitivity_and_tilt(
    numerics: Numerics,
    wavelength_nm: float,
    modulation_arcsec: float = 0.08,
    j_max: int = 120,
    pushpull_nm: float = 5.0,
    tilts_lambda_over_d: tuple[float, ...] = TILTS_LAMBDA_OVER_D,
    threads: int | None = None,
) -> dict:
    """Modal sensitivity curve and tilt response of one discretisation.

    Parameters
    ----------
    numerics : Numerics
    wavelength_nm : float
        Sensing wavelength, nm.
    modulation_arcsec : float
        Modulation radius on sky, arcsec.
    j_max : int
        Last Noll index of the curve.
    pushpull_nm : float
        Push-pull amplitude, nm RMS (small: the curve is the linear response).
    tilts_lambda_over_d : tuple of float
        Tip amplitudes for the tilt response, lambda/D at ``wavelength_nm``.
    threads : int, optional
        FFT worker threads.

    Returns
    -------
    dict
        ``s_ratio`` (s_j / s_tip for j = 2..j_max), ``s_tip`` (slope RMS per nm),
        ``tilt_response`` (mean Sx per tilt), and the sampling actually used.
    """
    o = PAPER_OPTICS
    geometry = make_geometry(
        o["detector_pupil_px"],
        numerics.oversampling,
        o["pupil_separation_px"],
        focal_sampling=numerics.focal_sampling,
    )
    n = geometry.n_phase
    pupil = circular_pupil(n, o["central_obstruction"], edge=numerics.pupil_edge)
    binary = circular_pupil(n, o["central_obstruction"])
    radius = modulation_radius_lambda_over_d(modulation_arcsec, wavelength_nm, o["diameter_m"])
    points = modulation_points_for_spacing(radius, numerics.point_spacing_lambda_over_d)
    backend = FFTBackend(numerics.precision, threads, wisdom=WisdomFile.default(numerics.precision))
    pyramid = Pyramid(
        wavelength_nm,
        o["diameter_m"],
        modulation_arcsec,
        geometry,
        pupil=pupil,
        n_modulation_points=points,
        backend=backend,
        method=numerics.method,
    )
    # One valid map for every discretisation: detector pixels at least half inside the
    # exact annulus (area fractions at detector scale), so the same pixels are compared.
    valid = circular_pupil(o["detector_pupil_px"], o["central_obstruction"], "grey", 64) >= 0.5
    slopes = SlopeComputer(geometry, valid)
    slopes.set_reference(pyramid.intensity(np.zeros((n, n))))

    modes = zernike_modes(j_max, n, binary)
    stack = np.concatenate([pushpull_nm * modes, -pushpull_nm * modes])
    x = (np.arange(n) + 0.5 - n / 2) / n  # pupil coordinate in units of D
    tilts = np.array(
        [t * wavelength_nm * x[None, :] * np.ones((n, 1)) for t in tilts_lambda_over_d]
    )
    images = pyramid.intensities(np.concatenate([stack, tilts]))
    s = slopes(images)
    m = len(modes)
    diff = (s[:m] - s[m : 2 * m]) / (2 * pushpull_nm)
    sens = np.sqrt(np.mean(diff**2, axis=1))
    half = slopes.n_slopes // 2
    tilt_response = s[2 * m :, :half].mean(axis=1)
    return {
        "numerics": asdict(numerics),
        "label": numerics.label(),
        "wavelength_nm": wavelength_nm,
        "modulation_arcsec": modulation_arcsec,
        "phase_px": n,
        "fft_size": geometry.fft_size,
        "focal_px_per_lambda_over_d": geometry.focal_px_per_lambda_over_d,
        "modulation_points": points,
        "modulation_lambda_over_d": radius,
        "noll": list(range(2, j_max + 1)),
        "s_tip": float(sens[0]),
        "s_ratio": (sens / sens[0]).tolist(),
        "tilts_lambda_over_d": list(tilts_lambda_over_d),
        "tilt_response": tilt_response.tolist(),
    }


def relative_change(result: dict, reference: dict) -> dict:
    """Median and maximum relative change of the curve and tilt response, against ``reference``.

    The tip ratio is 1 by construction and left out.
    """
    a = np.asarray(result["s_ratio"])[1:]
    b = np.asarray(reference["s_ratio"])[1:]
    curve = np.abs(a / b - 1.0)
    ta = np.asarray(result["tilt_response"])
    tb = np.asarray(reference["tilt_response"])
    tilt = np.abs(ta / tb - 1.0)
    return {
        "curve_median": float(np.median(curve)),
        "curve_max": float(curve.max()),
        "curve_max_noll": int(np.argmax(curve) + 3),
        "s_tip": float(abs(result["s_tip"] / reference["s_tip"] - 1.0)),
        "tilt_max": float(tilt.max()),
        "tilt_at_max_lambda_over_d": float(tilt[-1]),
    }
