"""The energy resolution an MKID needs to register a dispersive pyramid's pupils.

Behind a prism pyramid each wavelength's pupil images sit at their own offset
``d(lambda)`` (:func:`soapy_pwfs.optics.dispersion.pupil_offset_px`, detector px). An
MKID sorts the photons into energy bins, and each bin has its own reference and
interaction matrix: the pupils of a bin are registered where its photons land on
average. A photon *measured* in bin ``j`` has a true wavelength distributed as
``s(lambda) P(j | lambda)`` (the source spectrum times the probability that the
detector's resolving power R puts it in ``j``), so its pupil sits
``d(lambda) - mean_j(d)`` from the bin's registration. A bin is within the limit when a
share ``coverage`` (0.95) of its photons is within ``+-limit_px`` (the paper's 0.1 px)
of its registration; a binning is within the limit when every bin is.

Two limits bracket the answer:

- at R = infinity the spread is the bin's own width in offset: a bin too wide in
  ``d`` fails whatever the detector (more, or better placed, bins are needed);
- with infinitely many bins each photon is registered at its own measured wavelength,
  and only the energy error remains: ``|d'(lambda)| sigma_lambda`` with
  ``sigma_lambda = lambda / (2.355 R)``, so R needs to reach
  ``z lambda |d'(lambda)| / (2.355 limit)`` at every wavelength (``z`` the normal
  quantile of the coverage).

Bins are placed either equal in wavelength (``equal_width``) or with equal variation of
the offset (``equal_offset``: narrow where the glass disperses fast, the best placement
for registration). Wavelengths in nm, offsets in detector px.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.special import ndtri

from soapy_pwfs.detectors.energy import FWHM_PER_SIGMA, bin_probabilities, resolving_power_at
from soapy_pwfs.errors import ParameterError

BINNINGS = ("equal_offset", "equal_width")


def equal_width_edges(lower_nm: float, upper_nm: float, n_bins: int) -> np.ndarray:
    """``n_bins + 1`` edges, equal steps in wavelength, nm."""
    _check_range(lower_nm, upper_nm, n_bins)
    return np.linspace(lower_nm, upper_nm, n_bins + 1)


def equal_offset_edges(
    wavelengths_nm: np.ndarray, offsets_px: np.ndarray, n_bins: int
) -> np.ndarray:
    """Edges with an equal variation of the pupil offset in every bin, nm.

    The cumulative ``integral |d'(lambda)| d lambda`` over the grid is split in
    ``n_bins`` equal parts (equal-width bins where the offset does not vary at all).

    Parameters
    ----------
    wavelengths_nm : numpy.ndarray
        Increasing grid, nm; its ends are the outer edges.
    offsets_px : numpy.ndarray
        Pupil offset on that grid, px.
    n_bins : int
    """
    lam = np.asarray(wavelengths_nm, dtype=float)
    _check_range(float(lam[0]), float(lam[-1]), n_bins)
    variation = np.concatenate(([0.0], np.cumsum(np.abs(np.diff(offsets_px)))))
    if variation[-1] <= 0.0:
        return np.linspace(lam[0], lam[-1], n_bins + 1)
    targets = np.linspace(0.0, variation[-1], n_bins + 1)
    # Flat stretches make the cumulative variation non-strictly increasing: interpolate
    # on its strictly increasing points only.
    keep = np.concatenate(([True], np.diff(variation) > 0.0))
    edges = np.interp(targets, variation[keep], lam[keep])
    edges[0], edges[-1] = lam[0], lam[-1]
    return edges


@dataclass(frozen=True)
class BinSpread:
    """Where each bin's pupils are registered and how far its photons land from it.

    Attributes
    ----------
    registration_px : numpy.ndarray
        (n_bins,) photon-weighted mean offset of the photons measured in each bin, px.
    half_width_px : numpy.ndarray
        (n_bins,) half-width around the registration holding ``coverage`` of the bin's
        photons, px.
    rms_px : numpy.ndarray
        (n_bins,) RMS of the offsets about the registration, px.
    photon_share : numpy.ndarray
        (n_bins,) share of all detected photons measured in each bin.
    """

    registration_px: np.ndarray
    half_width_px: np.ndarray
    rms_px: np.ndarray
    photon_share: np.ndarray

    @property
    def worst_px(self) -> float:
        """The largest half-width over the bins that hold photons, px."""
        held = self.photon_share > 0
        return float(np.max(self.half_width_px[held])) if held.any() else 0.0


def bin_spread(
    wavelengths_nm: np.ndarray,
    offsets_px: np.ndarray,
    density: np.ndarray,
    edges_nm: np.ndarray,
    resolving_power: float,
    reference_wavelength_nm: float = 1000.0,
    resolution_scaling: str = "constant_energy_width",
    coverage: float = 0.95,
) -> BinSpread:
    """Registration and spread of every bin's pupil offsets for one resolving power.

    Parameters
    ----------
    wavelengths_nm : numpy.ndarray
        Uniform grid over the sensed range (the filter: no photon outside it), nm.
    offsets_px : numpy.ndarray
        Pupil offset on the grid, px.
    density : numpy.ndarray
        Detected photons per nm on the grid (any scale).
    edges_nm : numpy.ndarray
        ``n_bins + 1`` increasing bin edges, nm; the outer two are widened to 0 and
        infinity for the measurement (a photon measured outside the range still lands
        in the outer bin).
    resolving_power : float
        R at ``reference_wavelength_nm``; ``inf`` for perfect energy resolution.
    reference_wavelength_nm, resolution_scaling
        As :func:`soapy_pwfs.detectors.energy.resolving_power_at`.
    coverage : float
        Share of a bin's photons the half-width must hold, in (0, 1).
    """
    lam = np.asarray(wavelengths_nm, dtype=float)
    off = np.asarray(offsets_px, dtype=float)
    weight = np.asarray(density, dtype=float)
    edges = np.asarray(edges_nm, dtype=float)
    if not 0.0 < coverage < 1.0:
        raise ParameterError("coverage", f"must be in (0, 1) (got {coverage!r})")
    if lam.shape != off.shape or lam.shape != weight.shape or np.any(weight < 0):
        raise ParameterError("density", "needs one value >= 0 per wavelength, as the offsets have")
    n_bins = edges.size - 1
    measured_edges = edges.copy()
    measured_edges[0], measured_edges[-1] = 0.0, math.inf
    if math.isinf(resolving_power):
        index = np.clip(np.searchsorted(edges, lam, side="right") - 1, 0, n_bins - 1)
        probability = np.zeros((lam.size, n_bins))
        probability[np.arange(lam.size), index] = 1.0
    else:
        probability = bin_probabilities(
            lam, measured_edges, resolving_power, reference_wavelength_nm, resolution_scaling
        )
    photons = weight[:, None] * probability  # (wavelengths, bins)
    per_bin = photons.sum(axis=0)
    registration = np.zeros(n_bins)
    half_width = np.zeros(n_bins)
    rms = np.zeros(n_bins)
    for j in np.flatnonzero(per_bin > 0):
        w = photons[:, j] / per_bin[j]
        registration[j] = float(w @ off)
        distance = np.abs(off - registration[j])
        rms[j] = math.sqrt(float(w @ distance**2))
        order = np.argsort(distance)
        cumulative = np.cumsum(w[order])
        half_width[j] = float(np.interp(coverage, cumulative, distance[order]))
    total = per_bin.sum()
    return BinSpread(registration, half_width, rms, per_bin / total if total > 0 else per_bin)


def worst_half_width_px(*args: Any, **kwargs: Any) -> float:
    """:func:`bin_spread`'s worst half-width over the bins (same arguments), px."""
    return bin_spread(*args, **kwargs).worst_px


def required_resolving_power(
    wavelengths_nm: np.ndarray,
    offsets_px: np.ndarray,
    density: np.ndarray,
    edges_nm: np.ndarray,
    limit_px: float = 0.1,
    coverage: float = 0.95,
    reference_wavelength_nm: float = 1000.0,
    resolution_scaling: str = "constant_energy_width",
    resolving_powers: Sequence[float] | None = None,
) -> float | None:
    """The smallest R (at the reference wavelength) from which every bin is in the limit.

    Searched on ``resolving_powers`` (default 200 values log-spaced over 1-10 000): the
    smallest value from which every larger one passes too. Returns ``inf`` when only
    perfect resolution passes, and None when even that fails (the bins are too wide in
    offset: no detector registers them).
    """
    grid = np.sort(
        np.asarray(np.logspace(0, 4, 200) if resolving_powers is None else resolving_powers, float)
    )

    spread_at = functools.partial(
        worst_half_width_px,
        wavelengths_nm,
        offsets_px,
        density,
        edges_nm,
        reference_wavelength_nm=reference_wavelength_nm,
        resolution_scaling=resolution_scaling,
        coverage=coverage,
    )

    def passes(r: float) -> bool:
        return spread_at(r) <= limit_px

    if not passes(math.inf):
        return None
    needed = math.inf
    for r in grid[::-1]:
        if not passes(float(r)):
            break
        needed = float(r)
    return needed


def per_photon_resolving_power(
    wavelengths_nm: np.ndarray,
    offsets_px: np.ndarray,
    limit_px: float = 0.1,
    coverage: float = 0.95,
    reference_wavelength_nm: float = 1000.0,
    resolution_scaling: str = "constant_energy_width",
) -> float:
    """R (at the reference) that registers every photon within the limit, bins unlimited.

    ``R(lambda) >= z lambda |d'(lambda)| / (2.355 limit)`` at every wavelength of the
    grid, expressed at the reference wavelength through the resolution scaling; ``z`` is
    the normal quantile holding ``coverage`` within +-z sigma.
    """
    lam = np.asarray(wavelengths_nm, dtype=float)
    slope = np.abs(np.gradient(np.asarray(offsets_px, dtype=float), lam))
    z = float(ndtri(0.5 + 0.5 * coverage))
    needed_here = z * lam * slope / (FWHM_PER_SIGMA * limit_px)
    # R scales as resolving_power_at(lambda, R0) = R0 f(lambda): R0 >= needed / f.
    scale = resolving_power_at(lam, 1.0, reference_wavelength_nm, resolution_scaling)  # type: ignore[arg-type]
    return float(np.max(needed_here / scale))


def bin_registration_table(
    wavelengths_nm: np.ndarray,
    offsets_px: np.ndarray,
    density: np.ndarray,
    bin_counts: Sequence[int],
    resolving_powers: Sequence[float],
    limit_px: float = 0.1,
    coverage: float = 0.95,
    reference_wavelength_nm: float = 1000.0,
    resolution_scaling: str = "constant_energy_width",
) -> list[dict[str, Any]]:
    """One row per (binning, bin count): R needed and the worst spread at each R."""
    rows = []
    for binning in BINNINGS:
        for n in bin_counts:
            if binning == "equal_width":
                edges = equal_width_edges(wavelengths_nm[0], wavelengths_nm[-1], n)
            else:
                edges = equal_offset_edges(wavelengths_nm, offsets_px, n)
            needed = required_resolving_power(
                wavelengths_nm,
                offsets_px,
                density,
                edges,
                limit_px,
                coverage,
                reference_wavelength_nm,
                resolution_scaling,
            )
            spread_at = functools.partial(
                worst_half_width_px,
                wavelengths_nm,
                offsets_px,
                density,
                edges,
                reference_wavelength_nm=reference_wavelength_nm,
                resolution_scaling=resolution_scaling,
                coverage=coverage,
            )
            worst = {r: spread_at(r) for r in resolving_powers}
            rows.append(
                {
                    "binning": binning,
                    "n_bins": int(n),
                    "edges_nm": [round(float(e), 1) for e in edges],
                    "required_resolving_power": needed,
                    "worst_half_width_px": {f"{r:g}": round(v, 4) for r, v in worst.items()},
                }
            )
    return rows


def _check_range(lower_nm: float, upper_nm: float, n_bins: int) -> None:
    if not (math.isfinite(lower_nm) and math.isfinite(upper_nm) and 0 < lower_nm < upper_nm):
        raise ParameterError(
            "lower_nm", f"the range must satisfy 0 < lower < upper (got {lower_nm}, {upper_nm})"
        )
    if int(n_bins) != n_bins or n_bins < 1:
        raise ParameterError("n_bins", f"must be a whole number >= 1 (got {n_bins!r})")
