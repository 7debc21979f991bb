"""Band centres, measured-bin edges and the band-confusion matrix of an MKID.

The bands are given by their centres (strictly ascending) and optionally their full
widths; the read-out's bins by ``n_bands + 1`` edges (default: midpoints between
centres, outer edges 0 and +inf). :func:`band_confusion_matrix` is the probability
that a photon of each band is measured in each bin, for monochromatic bands or a flat
photon spectrum per nm across each band (Gaussian energy error of FWHM E / R).

Wavelengths in nm.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from soapy_pwfs.detectors.energy import (
    FWHM_PER_SIGMA,
    ResolutionScaling,
    bin_probabilities,
    check_resolving_power,
    resolving_power_at,
)

__all__ = ["band_confusion_matrix", "default_band_edges"]


def check_band_wavelengths(band_wavelengths_nm: Sequence[float]) -> np.ndarray:
    wl = np.asarray(band_wavelengths_nm, dtype=np.float64)
    if wl.ndim != 1 or wl.size == 0:
        raise ValueError(
            "band_wavelengths_nm must be a non-empty 1-D sequence of band centre "
            f"wavelengths in nm (got shape {wl.shape})"
        )
    if not np.all(np.isfinite(wl)) or np.any(wl <= 0.0):
        raise ValueError(f"band_wavelengths_nm must all be finite and > 0 nm (got {wl.tolist()})")
    if np.any(np.diff(wl) <= 0.0):
        raise ValueError(
            "band_wavelengths_nm must be strictly ascending and distinct "
            f"(got {wl.tolist()}); sort them from blue to red"
        )
    return wl


def default_band_edges(band_wavelengths_nm: Sequence[float]) -> np.ndarray:
    """Measured-band bin edges at the midpoints between adjacent band centres.

    Parameters
    ----------
    band_wavelengths_nm : sequence of float
        Band centre wavelengths [nm], strictly ascending, > 0.

    Returns
    -------
    numpy.ndarray
        ``(n_bands + 1,)`` edges [nm]; the outer edges are 0 and +inf so that the
        bins cover every measured energy.
    """
    wl = check_band_wavelengths(band_wavelengths_nm)
    mid = 0.5 * (wl[1:] + wl[:-1])
    return np.concatenate(([0.0], mid, [np.inf]))


def check_band_edges(band_edges_nm: Sequence[float] | None, wl: np.ndarray) -> np.ndarray:
    if band_edges_nm is None:
        return default_band_edges(wl)
    edges = np.asarray(band_edges_nm, dtype=np.float64)
    if edges.shape != (wl.size + 1,):
        raise ValueError(
            f"band_edges_nm must have len(band_wavelengths_nm) + 1 = {wl.size + 1} "
            f"entries (got shape {edges.shape})"
        )
    if np.any(np.isnan(edges)) or edges[0] < 0.0 or np.any(np.diff(edges) <= 0.0):
        raise ValueError(
            "band_edges_nm must be >= 0 nm and strictly ascending "
            f"(got {edges.tolist()}); use 0 and inf as outer edges to cover all energies"
        )
    # Each band must be measured, at perfect resolution, in its own bin; otherwise
    # the band index of the measured cube would not match the input band index.
    if np.any(wl <= edges[:-1]) or np.any(wl >= edges[1:]):
        raise ValueError(
            "band_edges_nm must bracket each band centre strictly "
            f"(edges {edges.tolist()}, centres {wl.tolist()}); put edge i below "
            "centre i and edge i+1 above it"
        )
    return edges


def band_confusion_matrix(
    band_wavelengths_nm: Sequence[float],
    band_edges_nm: Sequence[float] | None = None,
    resolving_power: float = math.inf,
    reference_wavelength_nm: float = 1000.0,
    resolution_scaling: ResolutionScaling = "constant_energy_width",
    band_widths_nm: Sequence[float] | None = None,
) -> np.ndarray:
    """Probability that a photon of one band is measured in each band bin.

    A photon of true energy E is measured with a Gaussian energy error of FWHM
    E / R(lambda), and is assigned to the bin whose wavelength range contains
    hc / E_measured. Without ``band_widths_nm`` every photon of a band has the band
    centre's energy; with it, the true wavelengths of band i are spread uniformly
    (a flat photon spectrum per nm) over ``centre_i -+ width_i / 2`` and the matrix
    is the average over them, so photons near a bin edge are misassigned even when
    the centres are far apart.

    Parameters
    ----------
    band_wavelengths_nm : sequence of float
        Band centre wavelengths [nm], strictly ascending, > 0.
    band_edges_nm : sequence of float or None
        ``n_bands + 1`` measured-bin edges [nm], ascending. Default: midpoints between
        centres, outer edges 0 and +inf. Photons measured outside finite outer edges
        are rejected, so their rows then sum to less than 1.
    resolving_power : float
        R0 at ``reference_wavelength_nm`` [dimensionless]; ``inf`` gives the identity.
    reference_wavelength_nm : float
        Wavelength at which R = R0 [nm].
    resolution_scaling : {"constant_energy_width", "constant_R", "fano"}
        Wavelength dependence of R, see
        :func:`~soapy_pwfs.detectors.energy.resolving_power_at`.
    band_widths_nm : sequence of float or None
        Full width of each band's true spectrum [nm], one per band, each > 0 and
        < 2 x its centre. ``None`` (default): monochromatic bands at their centres.
        At infinite resolution the widths do not matter only if each band lies
        inside its own bin; otherwise the matrix is the fraction of each band
        inside each bin.

    Returns
    -------
    numpy.ndarray
        ``(n_true_band, n_measured_band)`` matrix C, C[i, j] = P(measured in j | band i).
    """
    wl = check_band_wavelengths(band_wavelengths_nm)
    edges = check_band_edges(band_edges_nm, wl)
    nb = wl.size
    widths = check_band_widths(band_widths_nm, wl)
    if math.isinf(check_resolving_power(resolving_power)):
        if widths is None:
            # Edges strictly bracket the centres, so each band lands in its own bin.
            return np.eye(nb)
        lo, hi = wl - 0.5 * widths, wl + 0.5 * widths
        overlap = np.minimum(hi[:, None], edges[None, 1:]) - np.maximum(
            lo[:, None], edges[None, :-1]
        )
        fraction = np.clip(overlap, 0.0, None) / widths[:, None]
        # A band inside its own bin (contiguous bands ending on the bin edges included,
        # up to round-off) is exactly the identity row, as without widths.
        fraction[fraction < FRACTION_ROUND_OFF] = 0.0
        own = np.diag(fraction) > 1.0 - FRACTION_ROUND_OFF
        fraction[own] = np.eye(nb)[own]
        return fraction
    lam_true, weights = _band_wavelength_nodes(
        wl, widths, resolving_power, reference_wavelength_nm, resolution_scaling
    )
    probabilities = bin_probabilities(
        lam_true.ravel(), edges, resolving_power, reference_wavelength_nm, resolution_scaling
    ).reshape(*lam_true.shape, nb)
    return np.einsum("bk,bkj->bj", weights, probabilities)


def check_band_widths(band_widths_nm: Sequence[float] | None, wl: np.ndarray) -> np.ndarray | None:
    if band_widths_nm is None:
        return None
    widths = np.asarray(band_widths_nm, dtype=np.float64)
    if widths.shape != wl.shape:
        raise ValueError(
            f"band_widths_nm must have one width per band ({wl.size}) (got shape {widths.shape})"
        )
    if not np.all(np.isfinite(widths)) or np.any(widths <= 0.0) or np.any(widths >= 2.0 * wl):
        raise ValueError(
            f"band_widths_nm must be finite, > 0 and < 2 x the band centre (got "
            f"{widths.tolist()} nm for centres {wl.tolist()} nm); use None for "
            "monochromatic bands"
        )
    return widths


#: Fractions of a band this small are round-off of band ends placed on bin edges.
FRACTION_ROUND_OFF = 1e-9
#: Gauss-Legendre nodes per panel of the in-band wavelength integral.
_NODES_PER_PANEL = 8
#: Panels per energy-resolution sigma (in wavelength) across a band, and the cap.
_PANELS_PER_SIGMA = 2.0
_MAX_PANELS = 4096


def _band_wavelength_nodes(
    wl: np.ndarray,
    widths: np.ndarray | None,
    resolving_power: float,
    reference_wavelength_nm: float,
    resolution_scaling: ResolutionScaling,
) -> tuple[np.ndarray, np.ndarray]:
    """True wavelengths [nm] and weights (sum 1 per band) of a flat in-band spectrum.

    Composite Gauss-Legendre over each band, with panels no wider than half the
    narrowest wavelength sigma of the energy response, so that the step of the bin
    probability at a bin edge (width ~ sigma) is resolved. ``(n_bands, n_nodes)``.
    """
    if widths is None:
        return wl[:, None], np.ones((wl.size, 1))
    lo, hi = wl - 0.5 * widths, wl + 0.5 * widths
    # sigma_lambda / lambda = sigma_E / E = 1 / (R FWHM_PER_SIGMA); the narrowest
    # sigma of a band is at one of its ends.
    ends = np.concatenate((lo, hi))
    r_ends = resolving_power_at(ends, resolving_power, reference_wavelength_nm, resolution_scaling)
    sigma_min = np.min(ends / (r_ends * FWHM_PER_SIGMA))
    n_panels = int(np.clip(np.ceil(_PANELS_PER_SIGMA * np.max(widths) / sigma_min), 4, _MAX_PANELS))
    x, w = np.polynomial.legendre.leggauss(_NODES_PER_PANEL)
    panel = (np.arange(n_panels)[:, None] + 0.5 * (x[None, :] + 1.0)).ravel() / n_panels
    weights = np.tile(w, n_panels) / (2.0 * n_panels)
    lam = lo[:, None] + (hi - lo)[:, None] * panel[None, :]
    return lam, np.broadcast_to(weights, lam.shape).copy()
