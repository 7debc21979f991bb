"""Per-band modulation of a pyramid sensor: the one place these numbers are computed.

A tip-tilt modulator moves the beam by one angle on sky, so every band shares the
modulation in arcsec while its radius in lambda/D scales as 1/lambda. From that radius
follow the number of modulation points (the spacing rule) and whether the circle, plus
a margin for the PSF core, stays inside the focal field of view of the FFT grid. The
optics (:class:`~soapy_pwfs.optics.pyramid.Pyramid`,
:class:`~soapy_pwfs.optics.polychromatic.PolychromaticPyramid`), the configuration
checks and ``soapy_pwfs info`` all ask :func:`band_modulations`, so they cannot drift
apart.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from soapy_pwfs.errors import ParameterError
from soapy_pwfs.optics.geometry import ARCSEC_RAD, PyramidGeometry, lambda_over_d_rad

#: Focal-field margin kept free outside the modulation circle, lambda/D: the PSF core
#: and its first rings must stay on the pyramid for every modulation point.
FIELD_MARGIN_LAMBDA_OVER_D = 3.0


def default_modulation_points(
    radius_lambda_over_d: float, spacing_lambda_over_d: float = 1.0
) -> int:
    """Number of modulation points: spacing <= ``spacing_lambda_over_d`` along the circle.

    A multiple of 4 keeps the four pyramid faces equally sampled; no modulation gives
    a single point. The default spacing, 1 lambda/D, is the peers' rule; see
    docs/convergence.md for what finer spacings change.
    """
    if radius_lambda_over_d <= 0.0:
        return 1
    if not spacing_lambda_over_d > 0:
        raise ParameterError(
            "spacing_lambda_over_d", f"must be > 0 (got {spacing_lambda_over_d!r})"
        )
    path = 2.0 * math.pi * radius_lambda_over_d / spacing_lambda_over_d
    return 4 * max(1, math.ceil(path / 4.0 - 1e-9))


def modulation_radius_lambda_over_d(
    modulation_arcsec: float, wavelength_nm: float, diameter_m: float
) -> float:
    """Modulation radius in lambda/D at ``wavelength_nm`` for an angle fixed on sky."""
    return modulation_arcsec * ARCSEC_RAD / lambda_over_d_rad(wavelength_nm, diameter_m)


@dataclass(frozen=True)
class BandModulation:
    """Modulation of one band.

    Attributes
    ----------
    wavelength_nm : float
        Band centre, nm.
    modulation_lambda_over_d : float
        Modulation radius, lambda/D at this band.
    n_modulation_points : int
        Points on the modulation circle.
    max_modulation_lambda_over_d : float
        Largest radius that keeps the circle plus :data:`FIELD_MARGIN_LAMBDA_OVER_D`
        inside the focal field, lambda/D (the same for every band).
    max_modulation_arcsec : float
        The same limit on sky for this band, arcsec.
    """

    wavelength_nm: float
    modulation_lambda_over_d: float
    n_modulation_points: int
    max_modulation_lambda_over_d: float
    max_modulation_arcsec: float

    @property
    def fits_field(self) -> bool:
        """Whether the modulation circle and its margin stay inside the focal field."""
        return self.modulation_lambda_over_d <= self.max_modulation_lambda_over_d


def band_modulations(
    wavelengths_nm: Sequence[float],
    diameter_m: float,
    modulation_arcsec: float,
    geometry: PyramidGeometry,
    n_modulation_points: int | Sequence[int | None] | None = None,
    spacing_lambda_over_d: float = 1.0,
    require_fit: bool = True,
) -> tuple[BandModulation, ...]:
    """Modulation radius, points and field-of-view limit of every band.

    Parameters
    ----------
    wavelengths_nm : sequence of float
        Band centres, nm (> 0).
    diameter_m : float
        Telescope diameter, m (> 0).
    modulation_arcsec : float
        Modulation radius on sky, arcsec (>= 0), shared by all bands.
    geometry : PyramidGeometry
        Sampling, which sets the focal field of view.
    n_modulation_points : int or sequence of int, optional
        One count for all bands or one per band (None entries: the spacing rule).
        Default :func:`default_modulation_points` at ``spacing_lambda_over_d``.
    spacing_lambda_over_d : float
        Largest spacing of the default points along the circle, lambda/D.
    require_fit : bool
        Raise when a band's modulation does not fit the field (default); False
        returns the numbers with :attr:`BandModulation.fits_field` False instead.

    Returns
    -------
    tuple of BandModulation
        One per band, in the order given.

    Raises
    ------
    ParameterError
        Naming ``wavelengths_nm``, ``diameter_m``, ``modulation_arcsec`` or
        ``n_modulation_points``.
    """
    waves = [float(w) for w in wavelengths_nm]
    if not all(w > 0 for w in waves):
        raise ParameterError("wavelengths_nm", f"must all be > 0 (got {waves})")
    if not diameter_m > 0:
        raise ParameterError("diameter_m", f"must be > 0 (got {diameter_m})")
    if not modulation_arcsec >= 0:
        raise ParameterError("modulation_arcsec", f"must be >= 0 (got {modulation_arcsec})")
    counts = _counts_per_band(n_modulation_points, len(waves))
    limit = geometry.max_modulation_lambda_over_d(FIELD_MARGIN_LAMBDA_OVER_D)
    bands = []
    for w, count in zip(waves, counts, strict=True):
        radius = modulation_radius_lambda_over_d(modulation_arcsec, w, diameter_m)
        if count is None:
            count = default_modulation_points(radius, spacing_lambda_over_d)
        if int(count) < 1:
            raise ParameterError("n_modulation_points", f"must be >= 1 (got {count})")
        band = BandModulation(
            wavelength_nm=w,
            modulation_lambda_over_d=radius,
            n_modulation_points=int(count),
            max_modulation_lambda_over_d=limit,
            max_modulation_arcsec=limit * lambda_over_d_rad(w, diameter_m) / ARCSEC_RAD,
        )
        if require_fit and not band.fits_field:
            raise ParameterError(
                "modulation_arcsec", _beyond_field(band, modulation_arcsec, geometry)
            )
        bands.append(band)
    return tuple(bands)


def _counts_per_band(
    n_modulation_points: int | Sequence[int | None] | None, n_bands: int
) -> list[int | None]:
    if n_modulation_points is None or np.isscalar(n_modulation_points):
        return [n_modulation_points] * n_bands
    counts = list(n_modulation_points)
    if len(counts) != n_bands:
        raise ParameterError(
            "n_modulation_points", f"needs one value per band ({n_bands}), got {len(counts)}"
        )
    return counts


def _beyond_field(band: BandModulation, modulation_arcsec: float, geometry: PyramidGeometry) -> str:
    return (
        f"{modulation_arcsec:g} arcsec is {band.modulation_lambda_over_d:.1f} lambda/D at "
        f"{band.wavelength_nm:g} nm, beyond that band's focal field of view (radius "
        f"{geometry.field_of_view_lambda_over_d / 2:g} lambda/D less a "
        f"{FIELD_MARGIN_LAMBDA_OVER_D:g} lambda/D margin); use <= "
        f"{band.max_modulation_arcsec:.3f} arcsec or more phase pixels per detector pixel "
        "(oversampling)"
    )
