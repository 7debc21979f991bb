"""Guide-star photometry: from a stellar magnitude to mean photons per WFS frame.

The paper's two-wavelength study does not use a stellar spectrum: it "sets the photon
flux on the PWFS_500 and PWFS_1700 to be equal". That convention is the ``"equal"``
model here. Two spectral models are offered for comparison: a zero-colour (A0V-like)
``"stellar"`` spectrum interpolated between standard band zero points, and a Planck
``"blackbody"`` spectrum normalised to the magnitude in a reference band.

All counts are photons *arriving* at the wavefront sensor (after ``throughput``, before
detector quantum efficiency, which the detector model applies). They are means: photon
noise is drawn by the detector, not here.

Across a band the photons are not all at its centre: :func:`spectral_shape` gives the
source's relative photon spectral density per nm for each model (``"equal"``: flat per
nm inside each band; ``"table"``: a user CSV, :func:`read_spectrum_csv`), and
:func:`sample_weights` the share of a band's photons in each wavelength sample of a
:class:`~soapy_pwfs.optics.spectral.SpectralSampling` (docs/broadband.md).

Units: wavelengths and band widths in nm at the interface (as the rest of the package),
micrometres internally where the zero points are tabulated; areas in m^2, times in s.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Final

import aotools
import numpy as np
from numpy.typing import ArrayLike, NDArray

from soapy_pwfs.errors import ParameterError

__all__ = [
    "MAGNITUDE_RANGE",
    "MODELS",
    "STANDARD_BANDS",
    "SpectrumTable",
    "channel_spectra",
    "collecting_area_m2",
    "magnitude_for_photons",
    "photons_per_frame",
    "read_spectrum_csv",
    "sample_weights",
    "spectral_shape",
    "zero_point_photons_s_m2_um",
]

# Exact SI values (2019 redefinition).
PLANCK_J_S: Final[float] = 6.62607015e-34
SPEED_OF_LIGHT_M_S: Final[float] = 299_792_458.0
BOLTZMANN_J_K: Final[float] = 1.380649e-23

NM_PER_UM: Final[float] = 1.0e3
M_PER_UM: Final[float] = 1.0e-6

MODELS: Final[tuple[str, ...]] = ("equal", "stellar", "blackbody", "table")

# Magnitudes outside this window are almost certainly a unit or sign mistake (the Sun is
# -26.7, the faintest Hubble detections ~31); rejecting them catches e.g. a flux passed
# where a magnitude was expected.
MAGNITUDE_RANGE: Final[tuple[float, float]] = (-30.0, 35.0)

# Gauss-Legendre nodes for integrating the Planck spectrum across a band: the spectrum is
# smooth on the scale of any photometric band; 32 nodes match a 2e5-point trapezoid to
# < 1e-9 even over 0.3-2.5 um at 3000 K and 30000 K.
_N_QUADRATURE_NODES: Final[int] = 32

# Standard Johnson-Cousins / Bessell & Brett bands. Source: the zero-point table that
# aotools' FLUX_DICTIONARY reproduces (Bessell 1979; Bessell & Brett 1988, as tabulated
# in e.g. Allen's Astrophysical Quantities): centre (um), fractional width dlambda/lambda,
# and mag-0 flux density (Jy). aotools lists I at 1.0 um, but the same table puts Cousins I
# at 0.79 um (its 0.19 fractional width gives the 0.15 um Cousins width only at 0.79 um),
# so the centre is corrected here. Widths are dlambda = (dlambda/lambda) * centre; V gets
# the usual 0.088 um.
_AOTOOLS_CENTRE_CORRECTION_UM: Final[dict[str, float]] = {"I": 0.79}
_SUPPORTED_BANDS: Final[tuple[str, ...]] = ("U", "B", "V", "R", "I", "J", "H", "K")


def _build_standard_bands() -> dict[str, tuple[float, float]]:
    table: dict[str, tuple[float, float]] = {}
    for band in _SUPPORTED_BANDS:
        centre_um, fractional_width, _jansky = aotools.FLUX_DICTIONARY[band]
        centre_um = _AOTOOLS_CENTRE_CORRECTION_UM.get(band, centre_um)
        table[band] = (float(centre_um), float(fractional_width * centre_um))
    return table


STANDARD_BANDS: Final[dict[str, tuple[float, float]]] = _build_standard_bands()
"""Band name -> (centre_um, width_um). See the source comment above."""


def _check_band_name(band: object, parameter: str) -> str:
    if not isinstance(band, str) or band not in STANDARD_BANDS:
        raise ParameterError(
            parameter,
            f"unknown band {band!r}; use one of {', '.join(STANDARD_BANDS)}",
        )
    return band


def zero_point_photons_s_m2_um(band: str) -> float:
    """Photon spectral flux density of a magnitude-0 star in a standard band.

    Parameters
    ----------
    band : str
        One of ``STANDARD_BANDS`` (U, B, V, R, I, J, H, K).

    Returns
    -------
    float
        Zero point in photons s^-1 m^-2 um^-1 at the band centre.

    Notes
    -----
    ``aotools.magnitude_to_flux(0, band)`` returns F_nu(Jy) * 1.51e7 * dlambda/lambda, the
    photon flux (photons s^-1 m^-2) over the band; dividing by the band width in um gives
    F_nu * 1.51e7 / lambda_um. V: 9.99e10, H: 1.02e10 (Bessell: 1.0e11, 1.0e10).
    """
    band = _check_band_name(band, "band")
    _centre_um, width_um = STANDARD_BANDS[band]
    return float(aotools.magnitude_to_flux(0.0, band)) / width_um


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


def _reference_photon_flux_s_m2(magnitude: float, reference_band: str) -> float:
    """Photons s^-1 m^-2 of a star over the whole standard width of its band."""
    _centre_um, width_um = STANDARD_BANDS[reference_band]
    return zero_point_photons_s_m2_um(reference_band) * width_um * 10.0 ** (-0.4 * magnitude)


def _zero_colour_density_s_m2_um(wavelength_um: NDArray[np.float64]) -> NDArray[np.float64]:
    """Zero-point photon flux density, interpolated log-log between the band centres."""
    nodes = sorted(STANDARD_BANDS.items(), key=lambda item: item[1][0])
    log_centres = np.log([centre for _, (centre, _w) in nodes])
    log_zero_points = np.log([zero_point_photons_s_m2_um(band) for band, _ in nodes])
    return np.exp(np.interp(np.log(wavelength_um), log_centres, log_zero_points))


def _log_planck_photon_radiance(
    wavelength_um: NDArray[np.float64], temperature_k: float
) -> NDArray[np.float64]:
    """Natural log of the Planck photon spectral radiance, up to an additive constant.

    n_lambda = 2 c / lambda^4 / (exp(x) - 1), x = h c / (lambda k T): photons, not energy,
    hence lambda^-4. Logs keep very cold or very hot stars from over/underflowing;
    log(exp(x) - 1) = x + log(1 - exp(-x)) is stable for every x > 0.
    """
    wavelength_m = wavelength_um * M_PER_UM
    x = PLANCK_J_S * SPEED_OF_LIGHT_M_S / (wavelength_m * BOLTZMANN_J_K * temperature_k)
    return -4.0 * np.log(wavelength_um) - (x + np.log(-np.expm1(-x)))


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
    integrand = np.exp(_log_planck_photon_radiance(wavelength_um, temperature_k) - log_offset)
    return half * (integrand @ weights)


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
    log_offset = float(_log_planck_photon_radiance(np.array([ref_centre_um]), temperature_k)[0])
    reference = _band_integral_relative(ref_lower, ref_upper, temperature_k, log_offset)[0]
    bands = _band_integral_relative(
        centres_um - 0.5 * widths_um, centres_um + 0.5 * widths_um, temperature_k, log_offset
    )
    # Normalisation: the photon count over the reference band's top-hat width equals that
    # of a star of this magnitude in that band, i.e. its reference-band magnitude is
    # `magnitude`.
    flux = _reference_photon_flux_s_m2(magnitude, reference_band) * bands / reference
    if not np.all(np.isfinite(flux)):
        raise ParameterError(
            "temperature_k",
            f"{temperature_k:g} K is too cold to normalise in the {reference_band} band; "
            "use a stellar temperature (>~ 500 K)",
        )
    return flux


@dataclass(frozen=True)
class SpectrumTable:
    """A source's photon spectrum read from a table, interpolated linearly.

    Attributes
    ----------
    wavelength_nm : numpy.ndarray
        Strictly increasing wavelengths [nm], > 0.
    photon_flux : numpy.ndarray
        Photon spectral flux density at each wavelength, photons per unit wavelength
        (any unit: only the shape counts, the magnitude sets the level), >= 0.
    source : str
        Where it was read from (for messages).
    """

    wavelength_nm: NDArray[np.float64]
    photon_flux: NDArray[np.float64]
    source: str = "table"

    def __post_init__(self) -> None:
        wl = np.asarray(self.wavelength_nm, dtype=np.float64)
        flux = np.asarray(self.photon_flux, dtype=np.float64)
        where = f"{self.source}: "
        if wl.ndim != 1 or wl.size < 2 or flux.shape != wl.shape:
            raise ParameterError(
                "spectrum_csv",
                f"{where}needs at least two rows of (wavelength_nm, photon_flux) "
                f"(got {wl.size} wavelengths and {flux.size} fluxes)",
            )
        if not np.all(np.isfinite(wl)) or np.any(wl <= 0.0) or np.any(np.diff(wl) <= 0.0):
            raise ParameterError(
                "spectrum_csv",
                f"{where}wavelength_nm must be finite, > 0 and strictly increasing",
            )
        if not np.all(np.isfinite(flux)) or np.any(flux < 0.0):
            bad = int(np.flatnonzero(~(np.isfinite(flux) & (flux >= 0.0)))[0])
            raise ParameterError(
                "spectrum_csv",
                f"{where}photon_flux must be finite and >= 0 (row {bad + 1}: "
                f"{flux[bad]!r} at {wl[bad]:g} nm)",
            )
        if not np.any(flux > 0.0):
            raise ParameterError("spectrum_csv", f"{where}photon_flux is zero everywhere")
        object.__setattr__(self, "wavelength_nm", wl)
        object.__setattr__(self, "photon_flux", flux)

    def __call__(self, wavelength_nm: ArrayLike) -> NDArray[np.float64]:
        """Photon flux density at ``wavelength_nm`` (linear interpolation; 0 outside)."""
        return np.interp(
            np.asarray(wavelength_nm, dtype=np.float64),
            self.wavelength_nm,
            self.photon_flux,
            left=0.0,
            right=0.0,
        )

    def integral(self, lower_nm: ArrayLike, upper_nm: ArrayLike) -> NDArray[np.float64]:
        """Exact integral of the interpolated flux over ``[lower, upper]`` [flux x nm]."""
        lo = np.atleast_1d(np.asarray(lower_nm, dtype=np.float64))
        hi = np.atleast_1d(np.asarray(upper_nm, dtype=np.float64))
        x, y = self.wavelength_nm, self.photon_flux
        cumulative = np.concatenate(([0.0], np.cumsum(0.5 * (y[1:] + y[:-1]) * np.diff(x))))

        def primitive(t: NDArray[np.float64]) -> NDArray[np.float64]:
            t = np.clip(t, x[0], x[-1])
            i = np.clip(np.searchsorted(x, t, side="right") - 1, 0, x.size - 2)
            dt = t - x[i]
            slope = (y[i + 1] - y[i]) / (x[i + 1] - x[i])
            return cumulative[i] + y[i] * dt + 0.5 * slope * dt**2

        return primitive(hi) - primitive(lo)

    def check_covers(self, lower_nm: float, upper_nm: float, what: str) -> None:
        """Raise ``ParameterError("spectrum_csv")`` unless the table spans the range."""
        first, last = float(self.wavelength_nm[0]), float(self.wavelength_nm[-1])
        if lower_nm < first * (1 - 1e-12) or upper_nm > last * (1 + 1e-12):
            raise ParameterError(
                "spectrum_csv",
                f"{self.source}: covers {first:g}-{last:g} nm but {what} spans "
                f"{lower_nm:g}-{upper_nm:g} nm; extend the table",
            )


def read_spectrum_csv(path: str | Path) -> SpectrumTable:
    """Read a photon spectrum table: CSV rows ``wavelength_nm, photon_flux``.

    A first row that is not numeric is taken as the header; ``#`` starts a comment
    line. The flux is photons per unit wavelength (per nm, any scale: the magnitude
    sets the level); an energy spectrum F_lambda must be multiplied by lambda first.

    Raises
    ------
    ParameterError
        Naming ``spectrum_csv``: missing or unreadable file, a row that is not two
        numbers, too few rows, unsorted wavelengths, negative or non-finite values.
    """
    where = Path(path)
    try:
        text = where.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise ParameterError(
            "spectrum_csv", f"cannot read {str(where)!r} ({exc.__class__.__name__})"
        ) from None
    rows = [
        row
        for row in csv.reader(
            line for line in text.splitlines() if not line.lstrip().startswith("#")
        )
        if row and any(cell.strip() for cell in row)
    ]
    values = []
    for number, row in enumerate(rows):
        try:
            if len(row) != 2:
                raise ValueError
            values.append((float(row[0]), float(row[1])))
        except ValueError:
            if number == 0:
                continue  # the header
            raise ParameterError(
                "spectrum_csv",
                f"{where}: row {number + 1} {row!r} is not two numbers "
                "(wavelength_nm, photon_flux)",
            ) from None
    table = np.array(values, dtype=np.float64).reshape(-1, 2)
    return SpectrumTable(table[:, 0], table[:, 1], source=str(where))


SpectralShape = Callable[[NDArray[np.float64]], NDArray[np.float64]]


def spectral_shape(
    model: str,
    temperature_k: float | None = None,
    spectrum: SpectrumTable | None = None,
) -> SpectralShape | None:
    """Relative photon spectral density per nm of the source, as a function of nm.

    Parameters
    ----------
    model : {"equal", "stellar", "blackbody", "table"}
        ``"equal"``: None (flat per nm inside each band, the paper's convention);
        ``"stellar"``: the zero-colour density interpolated log-log between the band
        zero points (the same interpolation :func:`photons_per_frame` uses);
        ``"blackbody"``: Planck photon radiance at ``temperature_k``; ``"table"``:
        ``spectrum``.
    temperature_k : float, optional
        Blackbody temperature [K] (``"blackbody"`` only).
    spectrum : SpectrumTable, optional
        The table (``"table"`` only).

    Returns
    -------
    callable or None
        ``shape(wavelength_nm) -> density`` (arbitrary scale, >= 0), or None for flat.
    """
    if model == "equal":
        return None
    if model == "stellar":
        return lambda wl: _zero_colour_density_s_m2_um(np.asarray(wl) / NM_PER_UM)
    if model == "blackbody":
        if temperature_k is None or not temperature_k > 0:
            raise ParameterError("temperature_k", "is required by model='blackbody'; give it in K")
        temperature = float(temperature_k)
        # Relative to the density at 1 um, so the exponent stays representable.
        offset = float(_log_planck_photon_radiance(np.array([1.0]), temperature)[0])
        return lambda wl: np.exp(
            _log_planck_photon_radiance(np.asarray(wl) / NM_PER_UM, temperature) - offset
        )
    if model == "table":
        if spectrum is None:
            raise ParameterError("spectrum_csv", "is required by model='table'")
        return spectrum
    raise ParameterError("model", f"unknown model {model!r}; use one of {', '.join(MODELS)}")


#: Gauss-Legendre nodes per sample sub-interval when integrating a spectral shape.
_NODES_PER_SAMPLE: Final[int] = 8


def sample_weights(
    sampling,  # optics.spectral.SpectralSampling (duck-typed: no import cycle)
    shape: SpectralShape | None,
    efficiency: SpectralShape | None = None,
) -> NDArray[np.float64]:
    """Share of each band's photons carried by each of its wavelength samples.

    Parameters
    ----------
    sampling : SpectralSampling
        The samples (their sub-intervals ``lower_nm``-``upper_nm`` and rule).
    shape : callable or None
        Relative photon spectral density per nm (:func:`spectral_shape`); None: flat.
    efficiency : callable, optional
        Extra wavelength-dependent transmission x QE inside the bands (relative); the
        schema's throughput and QE are constant across a band and cancel here.

    Returns
    -------
    numpy.ndarray
        ``(n_samples,)`` weights, summing to 1 within each band: the photons of the
        sample's sub-interval (``midpoint``: the spectrum integrated over it;
        ``gauss_legendre``: the node's quadrature weight x the density at the node).
    """
    lo = np.asarray(sampling.lower_nm, dtype=np.float64)
    hi = np.asarray(sampling.upper_nm, dtype=np.float64)
    if shape is None and efficiency is None:
        raw = hi - lo
    elif sampling.rule == "gauss_legendre":
        wl = np.asarray(sampling.wavelengths_nm, dtype=np.float64)
        density = np.ones_like(wl) if shape is None else np.asarray(shape(wl), dtype=np.float64)
        if efficiency is not None:
            density = density * np.asarray(efficiency(wl), dtype=np.float64)
        raw = (hi - lo) * density
    elif isinstance(shape, SpectrumTable) and efficiency is None:
        raw = shape.integral(lo, hi)
    else:
        x, w = np.polynomial.legendre.leggauss(_NODES_PER_SAMPLE)
        half, mid = 0.5 * (hi - lo), 0.5 * (hi + lo)
        nodes = mid[:, None] + half[:, None] * x[None, :]
        density = np.ones_like(nodes) if shape is None else np.asarray(shape(nodes))
        if efficiency is not None:
            density = density * np.asarray(efficiency(nodes))
        raw = half * (density @ w)
    return sampling.with_weights(raw).weights


def channel_spectra(
    sampling,  # optics.spectral.SpectralSampling
    shape: SpectralShape | None,
    cells_per_sample: int = 8,
) -> tuple[list[NDArray[np.float64]], list[NDArray[np.float64]]]:
    """True-wavelength distribution of each sample's photons, as piecewise-flat cells.

    Parameters
    ----------
    sampling : SpectralSampling
        The samples.
    shape : callable or None
        Relative photon spectral density per nm; None: flat (one cell per sample).
    cells_per_sample : int
        Equal cells per sub-interval when the spectrum is not flat.

    Returns
    -------
    edges : list of numpy.ndarray
        Per sample, cell edges [nm] spanning its sub-interval.
    weights : list of numpy.ndarray
        Per sample, photon fraction of each cell (sum 1).
    """
    edges, weights = [], []
    for lo, hi in zip(sampling.lower_nm, sampling.upper_nm, strict=True):
        if shape is None:
            edges.append(np.array([lo, hi], dtype=np.float64))
            weights.append(np.ones(1))
            continue
        cell = lo + (hi - lo) * np.arange(cells_per_sample + 1) / cells_per_sample
        cell[-1] = hi
        if isinstance(shape, SpectrumTable):
            content = shape.integral(cell[:-1], cell[1:])
        else:
            x, w = np.polynomial.legendre.leggauss(4)
            half, mid = 0.5 * np.diff(cell), 0.5 * (cell[1:] + cell[:-1])
            content = half * (np.asarray(shape(mid[:, None] + half[:, None] * x)) @ w)
        total = content.sum()
        edges.append(cell)
        weights.append(
            content / total if total > 0 else np.full(cells_per_sample, 1.0 / cells_per_sample)
        )
    return edges, weights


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
    reference_band = _check_band_name(reference_band, "reference_band")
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
        flux = np.full(n_bands, _reference_photon_flux_s_m2(magnitude, reference_band))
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
        flux = _zero_colour_density_s_m2_um(centres_um) * widths_um * 10.0 ** (-0.4 * magnitude)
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
    return _reference_photon_flux_s_m2(magnitude, reference_band) * (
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
    reference_band = _check_band_name(reference_band, "reference_band")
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
        _reference_photon_flux_s_m2(0.0, reference_band)
        * collecting_area_m2(diameter, obstruction)
        * frame_time
        * transmission
    )
    magnitude = -2.5 * np.log10(photons / mag0_photons)
    return float(magnitude) if magnitude.ndim == 0 else magnitude
