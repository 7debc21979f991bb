"""Guide-star photometry: from a stellar magnitude to mean photons per WFS frame.

The paper's two-wavelength study does not use a stellar spectrum: it "sets the photon
flux on the PWFS_500 and PWFS_1700 to be equal". That convention is the ``"equal"``
model here. Two spectral models are offered for comparison: a zero-colour (A0V-like)
``"stellar"`` spectrum interpolated between standard band zero points, and a Planck
``"blackbody"`` spectrum normalised to the magnitude in a reference band; ``"table"``
normalises a tabulated spectrum the same way. The models' spectra and their share
inside each band are :mod:`~soapy_pwfs.physics.source_spectrum`'s, the bands and zero points
:mod:`~soapy_pwfs.physics.photometric_bands`'.

All counts are photons *arriving* at the wavefront sensor (after ``throughput``, before
detector quantum efficiency, which the detector model applies). They are means: photon
noise is drawn by the detector, not here.

Units: wavelengths and band widths in nm at the interface (as the rest of the package),
micrometres internally where the zero points are tabulated; areas in m^2, times in s.
"""

from __future__ import annotations

import math
from typing import Final

import numpy as np
from numpy.typing import ArrayLike, NDArray

from soapy_pwfs.errors import ParameterError
from soapy_pwfs.physics.photometric_bands import (
    NM_PER_UM,
    STANDARD_BANDS,
    check_band_name,
    reference_photon_flux_s_m2,
)
from soapy_pwfs.physics.source_spectrum import (
    MODELS,
    SpectrumTable,
    log_planck_photon_radiance,
    zero_colour_density_s_m2_um,
)

__all__ = [
    "MAGNITUDE_RANGE",
    "collecting_area_m2",
    "magnitude_for_photons",
    "photons_per_frame",
]

# Magnitudes outside this window are almost certainly a unit or sign mistake (the Sun is
# -26.7, the faintest Hubble detections ~31); rejecting them catches e.g. a flux passed
# where a magnitude was expected.
MAGNITUDE_RANGE: Final[tuple[float, float]] = (-30.0, 35.0)

# Gauss-Legendre nodes for integrating the Planck spectrum across a band: the spectrum is
# smooth on the scale of any photometric band; 32 nodes match a 2e5-point trapezoid to
# < 1e-9 even over 0.3-2.5 um at 3000 K and 30000 K.
_N_QUADRATURE_NODES: Final[int] = 32


def _check_scalar(
    value: object,
    parameter: str,
    *,
    low: float,
    high: float = math.inf,
    low_inclusive: bool = False,
    high_inclusive: bool = True,
    hint: str,
) -> float:
    """Return ``value`` as float if it is a finite real scalar in the given interval."""
    try:
        number = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise ParameterError(parameter, f"{hint} (got {value!r})") from None
    above = number >= low if low_inclusive else number > low
    below = number <= high if high_inclusive else number < high
    if not (math.isfinite(number) and above and below):
        raise ParameterError(parameter, f"{hint} (got {value!r})")
    return number


def _check_magnitude(magnitude: object) -> float:
    low, high = MAGNITUDE_RANGE
    return _check_scalar(
        magnitude,
        "magnitude",
        low=low,
        high=high,
        low_inclusive=True,
        hint=f"must be finite and within [{low:g}, {high:g}]",
    )


def _check_telescope(
    diameter_m: object, central_obstruction: object, frame_time_s: object
) -> tuple[float, float, float]:
    diameter = _check_scalar(
        diameter_m, "diameter_m", low=0.0, hint="must be a finite diameter > 0 in metres"
    )
    obstruction = _check_scalar(
        central_obstruction,
        "central_obstruction",
        low=0.0,
        high=1.0,
        low_inclusive=True,
        high_inclusive=False,
        hint="must be a fraction of the diameter in [0, 1)",
    )
    frame_time = _check_scalar(
        frame_time_s, "frame_time_s", low=0.0, hint="must be a finite exposure > 0 in seconds"
    )
    return diameter, obstruction, frame_time


def collecting_area_m2(diameter_m: float, central_obstruction: float = 0.0) -> float:
    """Collecting area of an annular telescope pupil.

    Parameters
    ----------
    diameter_m : float
        Outer pupil diameter in m, > 0.
    central_obstruction : float, optional
        Obstruction diameter as a fraction of ``diameter_m``, in [0, 1).

    Returns
    -------
    float
        Area in m^2: pi / 4 * D^2 * (1 - obstruction^2). Spiders are not modelled.
    """
    diameter, obstruction, _ = _check_telescope(diameter_m, central_obstruction, 1.0)
    return math.pi / 4.0 * diameter**2 * (1.0 - obstruction**2)


def _as_1d_positive(values: ArrayLike, parameter: str, unit: str) -> NDArray[np.float64]:
    try:
        array = np.atleast_1d(np.asarray(values, dtype=np.float64))
    except (TypeError, ValueError):
        raise ParameterError(parameter, f"must be numbers in {unit} (got {values!r})") from None
    if array.ndim != 1 or array.size == 0:
        raise ParameterError(
            parameter, f"must be a scalar or a non-empty 1-D sequence (got {values!r})"
        )
    if not np.all(np.isfinite(array)) or np.any(array <= 0.0):
        raise ParameterError(parameter, f"must be finite and > 0 in {unit} (got {values!r})")
    return array


def _check_throughput(throughput: ArrayLike, n_bands: int) -> NDArray[np.float64]:
    try:
        array = np.asarray(throughput, dtype=np.float64)
    except (TypeError, ValueError):
        raise ParameterError(
            "throughput", f"must be a number in (0, 1] (got {throughput!r})"
        ) from None
    if array.ndim > 1 or (array.ndim == 1 and array.size != n_bands):
        raise ParameterError(
            "throughput",
            f"must be a scalar or one value per band ({n_bands}) (got shape {array.shape})",
        )
    if not np.all(np.isfinite(array)) or np.any(array <= 0.0) or np.any(array > 1.0):
        raise ParameterError("throughput", f"must lie in (0, 1] (got {throughput!r})")
    return np.broadcast_to(array, (n_bands,)).astype(np.float64)


def _band_integral_relative(
    lower_um: NDArray[np.float64],
    upper_um: NDArray[np.float64],
    temperature_k: float,
    log_offset: float,
) -> NDArray[np.float64]:
    nodes, weights = np.polynomial.legendre.leggauss(_N_QUADRATURE_NODES)
    half = 0.5 * (upper_um - lower_um)
    mid = 0.5 * (upper_um + lower_um)
    wavelength_um = mid[:, None] + half[:, None] * nodes[None, :]
    integrand = np.exp(log_planck_photon_radiance(wavelength_um, temperature_k) - log_offset)
    return half * (integrand @ weights)


def _stellar_band_integral(
    centres_um: NDArray[np.float64], widths_um: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Zero-colour photons per s per m^2 over each band: the density integrated across
    the band, not the centre's density times the width (a 675 nm band at 787 nm has
    ~12 % more photons than its centre says: the density falls ~10x over 450-1800 nm
    and is convex)."""
    nodes, weights = np.polynomial.legendre.leggauss(_N_QUADRATURE_NODES)
    half = 0.5 * widths_um
    wavelength_um = centres_um[:, None] + half[:, None] * nodes[None, :]
    return half * (zero_colour_density_s_m2_um(wavelength_um) @ weights)


def _blackbody_photon_flux_s_m2(
    magnitude: float,
    centres_um: NDArray[np.float64],
    widths_um: NDArray[np.float64],
    temperature_k: float,
    reference_band: str,
) -> NDArray[np.float64]:
    ref_centre_um, ref_width_um = STANDARD_BANDS[reference_band]
    ref_lower = np.array([ref_centre_um - 0.5 * ref_width_um])
    ref_upper = np.array([ref_centre_um + 0.5 * ref_width_um])
    # Work relative to the spectrum at the reference centre so that the ratio of band
    # integrals stays representable however extreme the temperature.
    log_offset = float(log_planck_photon_radiance(np.array([ref_centre_um]), temperature_k)[0])
    reference = _band_integral_relative(ref_lower, ref_upper, temperature_k, log_offset)[0]
    bands = _band_integral_relative(
        centres_um - 0.5 * widths_um, centres_um + 0.5 * widths_um, temperature_k, log_offset
    )
    # Normalisation: the photon count over the reference band's top-hat width equals that
    # of a star of this magnitude in that band, i.e. its reference-band magnitude is
    # `magnitude`.
    flux = reference_photon_flux_s_m2(magnitude, reference_band) * bands / reference
    if not np.all(np.isfinite(flux)):
        raise ParameterError(
            "temperature_k",
            f"{temperature_k:g} K is too cold to normalise in the {reference_band} band; "
            "use a stellar temperature (>~ 500 K)",
        )
    return flux


def photons_per_frame(
    magnitude: float,
    band_wavelengths_nm: ArrayLike,
    band_widths_nm: ArrayLike | None,
    *,
    model: str,
    diameter_m: float,
    central_obstruction: float = 0.0,
    frame_time_s: float,
    throughput: ArrayLike = 1.0,
    temperature_k: float | None = None,
    reference_band: str = "V",
    spectrum: SpectrumTable | None = None,
) -> NDArray[np.float64]:
    """Mean photons per frame reaching the WFS in each spectral band.

    Parameters
    ----------
    magnitude : float
        Guide-star magnitude, finite, in [-30, 35]. For ``"equal"`` and ``"blackbody"`` it
        is the magnitude in ``reference_band``; for ``"stellar"`` it is the magnitude in
        every band (zero colour).
    band_wavelengths_nm : array_like
        Band centres in nm, scalar or 1-D, each > 0.
    band_widths_nm : array_like or None
        Full band widths in nm (scalar or one per band), each > 0. Ignored by ``"equal"``
        (may be None there); for the other models each band's lower edge must stay > 0.
    model : {"equal", "stellar", "blackbody"}
        ``"equal"`` (the paper's convention): every band receives the photon flux of a star
        of ``magnitude`` in ``reference_band`` integrated over that band's standard width
        (``STANDARD_BANDS``; V: 0.088 um). ``"stellar"``: zero-colour (A0V-like) star,
        photon flux density at each centre interpolated log-log between the band zero
        points (valid from U, 0.36 um, to K, 2.22 um), times the band width.
        ``"blackbody"``: Planck photon spectrum at ``temperature_k``, integrated across
        each band, normalised so that its ``reference_band`` magnitude is ``magnitude``.
        ``"table"``: ``spectrum`` integrated across each band, normalised the same way
        (the table must cover the bands and the reference band).
    diameter_m : float
        Telescope diameter in m, > 0.
    central_obstruction : float, optional
        Obstruction diameter as a fraction of ``diameter_m``, in [0, 1).
    frame_time_s : float
        WFS frame (integration) time in s, > 0.
    throughput : float or array_like, optional
        Telescope + WFS optical transmission, scalar or one per band, in (0, 1].
        Excludes detector QE.
    temperature_k : float, optional
        Blackbody temperature in K, > 0; required by ``"blackbody"`` and rejected by the
        other models.
    reference_band : str, optional
        Band of ``magnitude`` for ``"equal"``, ``"blackbody"`` and ``"table"`` (default V).
    spectrum : SpectrumTable, optional
        The source's photon spectrum; required by ``"table"`` and rejected otherwise.

    Returns
    -------
    numpy.ndarray
        Mean photons per frame in each band, shape ``(n_bands,)``.

    Raises
    ------
    ValueError
        (:class:`soapy_pwfs.errors.ParameterError`) naming the offending parameter.
    """
    magnitude = _check_magnitude(magnitude)
    if not isinstance(model, str) or model not in MODELS:
        raise ParameterError("model", f"unknown model {model!r}; use one of {', '.join(MODELS)}")
    reference_band = check_band_name(reference_band, "reference_band")
    centres_nm = _as_1d_positive(band_wavelengths_nm, "band_wavelengths_nm", "nm")
    n_bands = centres_nm.size
    widths_nm: NDArray[np.float64] | None = None
    if band_widths_nm is not None:
        widths_nm = _as_1d_positive(band_widths_nm, "band_widths_nm", "nm")
        if widths_nm.size not in (1, n_bands):
            raise ParameterError(
                "band_widths_nm",
                f"must be a scalar or one width per band ({n_bands}) (got {widths_nm.size})",
            )
        widths_nm = np.broadcast_to(widths_nm, (n_bands,)).astype(np.float64)
    elif model != "equal":
        raise ParameterError("band_widths_nm", f"is required by model={model!r}; give widths in nm")
    diameter, obstruction, frame_time = _check_telescope(
        diameter_m, central_obstruction, frame_time_s
    )
    transmission = _check_throughput(throughput, n_bands)
    if model == "blackbody":
        if temperature_k is None:
            raise ParameterError("temperature_k", "is required by model='blackbody'; give it in K")
        temperature = _check_scalar(
            temperature_k, "temperature_k", low=0.0, hint="must be a finite temperature > 0 K"
        )
    elif temperature_k is not None:
        raise ParameterError(
            "temperature_k", f"is only used by model='blackbody' (model={model!r})"
        )
    if model == "table" and spectrum is None:
        raise ParameterError("spectrum_csv", "is required by model='table'; give a CSV file")
    if model != "table" and spectrum is not None:
        raise ParameterError("spectrum_csv", f"is only used by model='table' (model={model!r})")

    area_s = collecting_area_m2(diameter, obstruction) * frame_time
    if model == "equal":
        flux = np.full(n_bands, reference_photon_flux_s_m2(magnitude, reference_band))
        return flux * area_s * transmission

    assert widths_nm is not None  # checked above; narrows the type
    centres_um = centres_nm / NM_PER_UM
    widths_um = widths_nm / NM_PER_UM
    if np.any(widths_um >= 2.0 * centres_um):
        raise ParameterError(
            "band_widths_nm",
            "must be smaller than twice band_wavelengths_nm so each band starts above 0 nm",
        )
    if model == "stellar":
        lowest_um = min(centre for centre, _w in STANDARD_BANDS.values())
        highest_um = max(centre for centre, _w in STANDARD_BANDS.values())
        if np.any(centres_um < lowest_um) or np.any(centres_um > highest_um):
            raise ParameterError(
                "band_wavelengths_nm",
                f"must lie within [{lowest_um * NM_PER_UM:g}, {highest_um * NM_PER_UM:g}] nm "
                "for model='stellar' (no extrapolation beyond the U and K zero points)",
            )
        flux = _stellar_band_integral(centres_um, widths_um) * 10.0 ** (-0.4 * magnitude)
    elif model == "table":
        assert spectrum is not None  # checked above; narrows the type
        flux = _table_photon_flux_s_m2(magnitude, centres_nm, widths_nm, spectrum, reference_band)
    else:
        flux = _blackbody_photon_flux_s_m2(
            magnitude, centres_um, widths_um, temperature, reference_band
        )
    return flux * area_s * transmission


def _table_photon_flux_s_m2(
    magnitude: float,
    centres_nm: NDArray[np.float64],
    widths_nm: NDArray[np.float64],
    spectrum: SpectrumTable,
    reference_band: str,
) -> NDArray[np.float64]:
    """Photons s^-1 m^-2 per band of a tabulated spectrum normalised in ``reference_band``."""
    lower, upper = centres_nm - 0.5 * widths_nm, centres_nm + 0.5 * widths_nm
    spectrum.check_covers(float(lower.min()), float(upper.max()), "wfs.wavelengths_nm")
    ref_centre_um, ref_width_um = STANDARD_BANDS[reference_band]
    ref_lo = (ref_centre_um - 0.5 * ref_width_um) * NM_PER_UM
    ref_hi = (ref_centre_um + 0.5 * ref_width_um) * NM_PER_UM
    first, last = float(spectrum.wavelength_nm[0]), float(spectrum.wavelength_nm[-1])
    if ref_lo < first or ref_hi > last:
        inside = [
            band
            for band, (c, w) in STANDARD_BANDS.items()
            if (c - 0.5 * w) * NM_PER_UM >= first and (c + 0.5 * w) * NM_PER_UM <= last
        ]
        raise ParameterError(
            "reference_band",
            f"{reference_band} ({ref_lo:g}-{ref_hi:g} nm) lies outside the spectrum table "
            f"({first:g}-{last:g} nm); use a band it covers ({', '.join(inside) or 'none'}) "
            "or extend the table",
        )
    reference = float(spectrum.integral(ref_lo, ref_hi)[0])
    if not reference > 0:
        raise ParameterError(
            "spectrum_csv", f"{spectrum.source}: no flux in the reference band {reference_band}"
        )
    return reference_photon_flux_s_m2(magnitude, reference_band) * (
        spectrum.integral(lower, upper) / reference
    )


def magnitude_for_photons(
    photons_per_frame: ArrayLike,
    *,
    diameter_m: float,
    central_obstruction: float = 0.0,
    frame_time_s: float,
    throughput: float = 1.0,
    reference_band: str = "V",
) -> float | NDArray[np.float64]:
    """Magnitude giving a photon count per band in the ``"equal"`` model.

    The inverse of ``photons_per_frame(..., model="equal")``, e.g. to draw a photon-flux
    axis beside a magnitude axis (the paper's "magnitude vs flux" figure).

    Parameters
    ----------
    photons_per_frame : float or array_like
        Mean photons per frame in one band, each finite and > 0.
    diameter_m : float
        Telescope diameter in m, > 0.
    central_obstruction : float, optional
        Obstruction diameter as a fraction of ``diameter_m``, in [0, 1).
    frame_time_s : float
        Frame time in s, > 0.
    throughput : float, optional
        Optical transmission in (0, 1] (same value as given to ``photons_per_frame``).
    reference_band : str, optional
        Band the magnitude refers to (default V).

    Returns
    -------
    float or numpy.ndarray
        Magnitude(s) in ``reference_band``; a float for scalar input.
    """
    reference_band = check_band_name(reference_band, "reference_band")
    diameter, obstruction, frame_time = _check_telescope(
        diameter_m, central_obstruction, frame_time_s
    )
    transmission = _check_scalar(
        throughput, "throughput", low=0.0, high=1.0, hint="must lie in (0, 1]"
    )
    try:
        photons = np.asarray(photons_per_frame, dtype=np.float64)
    except (TypeError, ValueError):
        raise ParameterError(
            "photons_per_frame", f"must be numbers > 0 (got {photons_per_frame!r})"
        ) from None
    if photons.size == 0 or not np.all(np.isfinite(photons)) or np.any(photons <= 0.0):
        raise ParameterError(
            "photons_per_frame", f"must be finite and > 0 (got {photons_per_frame!r})"
        )
    mag0_photons = (
        reference_photon_flux_s_m2(0.0, reference_band)
        * collecting_area_m2(diameter, obstruction)
        * frame_time
        * transmission
    )
    magnitude = -2.5 * np.log10(photons / mag0_photons)
    return float(magnitude) if magnitude.ndim == 0 else magnitude
