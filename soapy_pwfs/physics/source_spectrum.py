"""The guide star's photon spectrum: its models, tables and share inside each band.

A source model (:data:`MODELS`) sets the shape of the photon spectrum:
:func:`spectral_shape` gives its relative photon spectral density per nm (``"equal"``:
flat per nm inside each band, the paper's convention; ``"stellar"``: zero colour,
interpolated between the standard band zero points; ``"blackbody"``: Planck photon
radiance; ``"table"``: a user CSV, :func:`read_spectrum_csv`, a :class:`SpectrumTable`).
Across a band the photons are not all at its centre: :func:`sample_weights` gives the
share of a band's photons in each wavelength sample of a
:class:`~soapy_pwfs.optics.spectral.SpectralSampling` and :func:`channel_spectra` the
true-wavelength distribution of each sample's photons (docs/broadband.md). How many
photons a magnitude gives is :mod:`~soapy_pwfs.physics.photometry`'s.

Units: wavelengths in nm at the interface, micrometres where the zero points are
tabulated.
"""

from __future__ import annotations

import csv
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Final

import numpy as np
from numpy.typing import ArrayLike, NDArray

from soapy_pwfs.errors import ParameterError
from soapy_pwfs.physics.photometric_bands import (
    NM_PER_UM,
    STANDARD_BANDS,
    zero_point_photons_s_m2_um,
)

__all__ = [
    "MODELS",
    "SpectralShape",
    "SpectrumTable",
    "channel_spectra",
    "read_spectrum_csv",
    "read_two_column_csv",
    "sample_weights",
    "spectral_shape",
]

# Exact SI values (2019 redefinition).
PLANCK_J_S: Final[float] = 6.62607015e-34
SPEED_OF_LIGHT_M_S: Final[float] = 299_792_458.0
BOLTZMANN_J_K: Final[float] = 1.380649e-23
M_PER_UM: Final[float] = 1.0e-6

#: The source models, shared by the spectrum shapes here and the photometry.
MODELS: Final[tuple[str, ...]] = ("equal", "stellar", "blackbody", "table")


def zero_colour_density_s_m2_um(wavelength_um: NDArray[np.float64]) -> NDArray[np.float64]:
    """Zero-point photon flux density, interpolated log-log between the band centres."""
    nodes = sorted(STANDARD_BANDS.items(), key=lambda item: item[1][0])
    log_centres = np.log([centre for _, (centre, _w) in nodes])
    log_zero_points = np.log([zero_point_photons_s_m2_um(band) for band, _ in nodes])
    return np.exp(np.interp(np.log(wavelength_um), log_centres, log_zero_points))


def log_planck_photon_radiance(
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
    table = read_two_column_csv(path, "spectrum_csv", "photon_flux")
    return SpectrumTable(table[:, 0], table[:, 1], source=str(path))


def read_two_column_csv(path: str | Path, parameter: str, value: str) -> NDArray[np.float64]:
    """CSV rows ``wavelength_nm, VALUE`` as an ``(n, 2)`` array (a non-numeric first row
    is the header; ``#`` starts a comment line).

    Raises
    ------
    ParameterError
        Naming ``parameter``: an unreadable file or a row that is not two numbers.
    """
    where = Path(path)
    try:
        text = where.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise ParameterError(
            parameter, f"cannot read {str(where)!r} ({exc.__class__.__name__})"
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
                parameter,
                f"{where}: row {number + 1} {row!r} is not two numbers (wavelength_nm, {value})",
            ) from None
    return np.array(values, dtype=np.float64).reshape(-1, 2)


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
        return lambda wl: zero_colour_density_s_m2_um(np.asarray(wl) / NM_PER_UM)
    if model == "blackbody":
        if temperature_k is None or not temperature_k > 0:
            raise ParameterError("temperature_k", "is required by model='blackbody'; give it in K")
        temperature = float(temperature_k)
        # Relative to the density at 1 um, so the exponent stays representable.
        offset = float(log_planck_photon_radiance(np.array([1.0]), temperature)[0])
        return lambda wl: np.exp(
            log_planck_photon_radiance(np.asarray(wl) / NM_PER_UM, temperature) - offset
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
