"""The standard photometric bands (U to K) and their magnitude-0 photon fluxes.

Johnson-Cousins / Bessell & Brett bands as aotools tabulates them (the I band's centre
corrected, see the source comment), each as a centre and a width in um, and its zero
point: the photon spectral flux density of a magnitude-0 star. A star of magnitude m
in a band sends ``zero point x width x 10**(-0.4 m)`` photons per second and m^2 over
the band's standard width.

Units: micrometres where the zero points are tabulated; areas in m^2, times in s.
"""

from __future__ import annotations

from typing import Final

import aotools

from soapy_pwfs.errors import ParameterError

__all__ = ["NM_PER_UM", "STANDARD_BANDS", "zero_point_photons_s_m2_um"]

NM_PER_UM: Final[float] = 1.0e3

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


def check_band_name(band: object, parameter: str) -> str:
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
    band = check_band_name(band, "band")
    _centre_um, width_um = STANDARD_BANDS[band]
    return float(aotools.magnitude_to_flux(0.0, band)) / width_um


def reference_photon_flux_s_m2(magnitude: float, reference_band: str) -> float:
    """Photons s^-1 m^-2 of a star over the whole standard width of its band."""
    _centre_um, width_um = STANDARD_BANDS[reference_band]
    return zero_point_photons_s_m2_um(reference_band) * width_um * 10.0 ** (-0.4 * magnitude)
