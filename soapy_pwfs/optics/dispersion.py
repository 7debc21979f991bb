"""Chromatic pupil dispersion of a pyramid prism: glass, deviation, pupil offsets.

The model, step by step (docs/design.md, section 1: plain parameters, no config import):

1. **Glass.** The refractive index ``n(lambda)`` from the three-term Sellmeier formula
   ``n^2 - 1 = sum_i B_i lambda^2 / (lambda^2 - C_i)`` (lambda in um, C in um^2), with
   published coefficients (:data:`GLASSES`, each with its source and range).
2. **Deviation.** A face of a thin pyramid of base angle ``alpha`` deviates a beam by
   ``delta = (n - 1) alpha`` (small angles). A double pyramid (two pyramids of different
   glasses glued base to base, the second one inverted: Tozzi et al. 2008) deviates by
   ``delta = (n1 - 1) alpha1 - (n2 - 1) alpha2``; it is achromatic at ``lambda_d`` when
   ``alpha1 dn1/dlambda = alpha2 dn2/dlambda`` there (:func:`achromatic_angles`).
3. **Pupil position.** A camera (relay) lens of focal length ``f`` images the pupil; a
   beam deviated by ``delta`` lands at ``f tan(delta) ~ f delta`` from the optical axis.
   The four faces deviate along the diagonals, so each pupil centre sits at
   ``(+-h, +-h)`` with ``h = f delta / (sqrt(2) p)`` detector pixels of pitch ``p``.
   The layout fixes ``delta`` at the design wavelength: ``delta_d = sqrt(2) h p / f``
   (:func:`required_deviation_rad`). At any other wavelength the pupil centre is at
   ``h delta(lambda) / delta_d`` and its offset from where it sits at a reference
   (calibration) wavelength ``lambda_c`` is, along x and along y,
   ``d(lambda) = h (delta(lambda) - delta(lambda_c)) / delta_d`` (:func:`pupil_offset_px`).
   All four pupils move radially by the same amount, ``sqrt(2) |d|`` along the diagonal.

Assumptions (stated in docs/dispersion.md): thin prisms and paraxial angles; the relay
is achromatic and free of lateral colour, so the pupil image moves rigidly (no chromatic
magnification); the beam is telecentric at the pyramid, so the offset does not depend
on the field; only the face deviation is chromatic (the apex stays on the optical axis).
Offsets therefore scale linearly with ``h`` (pupil sampling) and do not depend on ``f``
or ``p`` separately; ``f`` and ``p`` set the physical prism angles only.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from soapy_pwfs.errors import ParameterError

#: Helium d line, nm (the wavelength of the catalogue index nd).
D_LINE_NM = 587.5618


@dataclass(frozen=True)
class Glass:
    """A glass described by a three-term Sellmeier formula.

    Attributes
    ----------
    name : str
        Catalogue name.
    b : tuple of float
        B1, B2, B3 (dimensionless).
    c_um2 : tuple of float
        C1, C2, C3, um^2.
    nd : float
        Catalogue index at the helium d line (587.56 nm), used to check the coefficients.
    range_um : tuple of float
        Wavelength range over which the formula is published, um.
    source : str
        Where the coefficients come from.
    """

    name: str
    b: tuple[float, float, float]
    c_um2: tuple[float, float, float]
    nd: float
    range_um: tuple[float, float]
    source: str

    def index(self, wavelength_nm: float | np.ndarray) -> np.ndarray:
        """Refractive index at ``wavelength_nm`` (nm), inside :attr:`range_um`."""
        lam = np.asarray(wavelength_nm, dtype=float) * 1e-3
        lo, hi = self.range_um
        if np.any(~((lam >= lo - 1e-12) & (lam <= hi + 1e-12))):
            raise ParameterError(
                "wavelength_nm",
                f"{self.name}'s Sellmeier formula is published for {lo * 1e3:g}-{hi * 1e3:g} nm "
                f"(got {np.atleast_1d(lam * 1e3).round(1).tolist()} nm); stay inside that range",
            )
        lam2 = lam * lam
        n2 = 1.0 + sum(b * lam2 / (lam2 - c) for b, c in zip(self.b, self.c_um2, strict=True))
        return np.sqrt(n2)

    def dn_dlambda(self, wavelength_nm: float | np.ndarray) -> np.ndarray:
        """Analytic dn/dlambda, per nm."""
        lam = np.asarray(wavelength_nm, dtype=float) * 1e-3
        lam2 = lam * lam
        # d(n^2)/d(lam) = sum_i -2 B_i C_i lam / (lam^2 - C_i)^2, per um
        dn2 = sum(
            -2.0 * b * c * lam / (lam2 - c) ** 2 for b, c in zip(self.b, self.c_um2, strict=True)
        )
        return dn2 / (2.0 * self.index(wavelength_nm)) * 1e-3

    def abbe_number(self) -> float:
        """Abbe number vd = (nd - 1) / (nF - nC)."""
        nd, nf, nc = self.index([D_LINE_NM, 486.1327, 656.2725])
        return float((nd - 1.0) / (nf - nc))


_SCHOTT = "Schott optical glass data sheet (Sellmeier coefficients), 2017-2023 catalogue"

#: The shipped glasses. Each reproduces its catalogue nd to 1e-5 (tested).
GLASSES: dict[str, Glass] = {
    g.name: g
    for g in (
        Glass(
            "N-BK7",
            (1.03961212, 0.231792344, 1.01046945),
            (0.00600069867, 0.0200179144, 103.560653),
            1.51680,
            (0.3, 2.5),
            _SCHOTT,
        ),
        Glass(
            "N-FK51A",
            (0.971247817, 0.216901417, 0.904651666),
            (0.00472301995, 0.0153575612, 168.68133),
            1.48656,
            (0.3, 2.5),
            _SCHOTT,
        ),
        Glass(
            "N-PK52A",
            (1.029607, 0.1880506, 0.736488165),
            (0.00516800155, 0.0166658798, 138.964129),
            1.49700,
            (0.3, 2.5),
            _SCHOTT,
        ),
        Glass(
            "N-F2",
            (1.39757037, 0.159201403, 1.26865430),
            (0.00995906143, 0.0546931752, 119.248346),
            1.62005,
            (0.32, 2.5),
            _SCHOTT,
        ),
        Glass(
            "N-SF2",
            (1.47343127, 0.163681849, 1.36920899),
            (0.0109019098, 0.0585683687, 127.404933),
            1.64769,
            (0.32, 2.5),
            _SCHOTT,
        ),
        Glass(
            "N-SF1",
            (1.60865158, 0.237725916, 1.51530653),
            (0.0119654879, 0.0590589722, 135.521676),
            1.71736,
            (0.37, 2.5),
            _SCHOTT,
        ),
        Glass(
            "fused silica",
            (0.6961663, 0.4079426, 0.8974794),
            (0.0684043**2, 0.1162414**2, 9.896161**2),
            1.45846,
            (0.21, 3.71),
            "Malitson, J. Opt. Soc. Am. 55, 1205 (1965)",
        ),
        Glass(
            "CaF2",
            (0.5675888, 0.4710914, 3.8484723),
            (0.050263605**2, 0.1003909**2, 34.649040**2),
            1.43385,
            (0.23, 9.7),
            "Malitson, Appl. Opt. 2, 1103 (1963); nd from the Schott/Hellma CaF2 data sheet",
        ),
    )
}


def glass(name: str) -> Glass:
    """A glass of :data:`GLASSES` by name (clear error listing the choices)."""
    try:
        return GLASSES[name]
    except KeyError:
        raise ParameterError(
            "glass", f"unknown glass {name!r}; choose from {sorted(GLASSES)}"
        ) from None


@dataclass(frozen=True)
class Prism:
    """A single or double thin pyramid.

    Attributes
    ----------
    glasses : tuple of Glass
        One glass (single pyramid) or two (double pyramid: the second is inverted).
    angles_rad : tuple of float
        Base angle of each pyramid's faces along their steepest direction, rad.
    """

    glasses: tuple[Glass, ...]
    angles_rad: tuple[float, ...]

    def __post_init__(self) -> None:
        if len(self.glasses) not in (1, 2) or len(self.angles_rad) != len(self.glasses):
            raise ParameterError(
                "glasses", "a prism has one glass and one angle, or two glasses and two angles"
            )

    def deviation_rad(self, wavelength_nm: float | np.ndarray) -> np.ndarray:
        """Face deviation, rad: (n-1) a, or (n1-1) a1 - (n2-1) a2."""
        first = (self.glasses[0].index(wavelength_nm) - 1.0) * self.angles_rad[0]
        if len(self.glasses) == 1:
            return first
        return first - (self.glasses[1].index(wavelength_nm) - 1.0) * self.angles_rad[1]

    def deviation_derivative_rad_per_nm(self, wavelength_nm: float | np.ndarray) -> np.ndarray:
        """d(delta)/d(lambda), rad per nm (analytic)."""
        first = self.glasses[0].dn_dlambda(wavelength_nm) * self.angles_rad[0]
        if len(self.glasses) == 1:
            return first
        return first - self.glasses[1].dn_dlambda(wavelength_nm) * self.angles_rad[1]

    @property
    def label(self) -> str:
        """'N-BK7' or 'CaF2/N-F2'."""
        return "/".join(g.name for g in self.glasses)


def single_prism(glass_name: str, deviation_rad: float, design_wavelength_nm: float) -> Prism:
    """Single pyramid whose faces deviate by ``deviation_rad`` at the design wavelength."""
    g = glass(glass_name)
    n = float(g.index(design_wavelength_nm))
    return Prism((g,), (deviation_rad / (n - 1.0),))


def achromatic_angles(
    glass1: Glass, glass2: Glass, deviation_rad: float, design_wavelength_nm: float
) -> tuple[float, float]:
    """Angle pair of a double pyramid with the given deviation and no dispersion at lambda_d.

    Solves ``(n1 - 1) a1 - (n2 - 1) a2 = delta`` and ``a1 n1' = a2 n2'`` (n' = dn/dlambda
    at ``design_wavelength_nm``).

    Returns
    -------
    tuple of float
        (alpha1, alpha2), rad.

    Raises
    ------
    ParameterError
        When the two glasses have the same dispersion-to-refractivity ratio (no solution),
        or the solution needs a negative angle (swap the glasses).
    """
    n1, n2 = (float(g.index(design_wavelength_nm)) for g in (glass1, glass2))
    d1, d2 = (float(g.dn_dlambda(design_wavelength_nm)) for g in (glass1, glass2))
    denominator = (n1 - 1.0) * d2 - (n2 - 1.0) * d1
    if abs(denominator) < 1e-12 * abs((n1 - 1.0) * d2):
        raise ParameterError(
            "glasses",
            f"{glass1.name} and {glass2.name} have the same relative dispersion at "
            f"{design_wavelength_nm:g} nm; pick a crown and a flint",
        )
    alpha1 = deviation_rad * d2 / denominator
    alpha2 = alpha1 * d1 / d2
    if alpha1 <= 0 or alpha2 <= 0:
        raise ParameterError(
            "glasses",
            f"{glass1.name}/{glass2.name} needs a negative angle for a positive deviation; "
            "put the glass of lower dispersion (the crown) first",
        )
    return alpha1, alpha2


def double_prism(
    glass1_name: str, glass2_name: str, deviation_rad: float, design_wavelength_nm: float
) -> Prism:
    """Double pyramid achromatised at ``design_wavelength_nm`` (see :func:`achromatic_angles`)."""
    g1, g2 = glass(glass1_name), glass(glass2_name)
    return Prism((g1, g2), achromatic_angles(g1, g2, deviation_rad, design_wavelength_nm))


def required_deviation_rad(
    pupil_centre_px: float, pixel_pitch_um: float, relay_focal_length_mm: float
) -> float:
    """Face deviation that puts each pupil centre ``pupil_centre_px`` from the axis.

    Parameters
    ----------
    pupil_centre_px : float
        Distance from the optical axis to a pupil centre along x (and along y), detector
        px: half the centre-to-centre separation of adjacent pupil images.
    pixel_pitch_um : float
        Detector pixel pitch, um.
    relay_focal_length_mm : float
        Focal length of the camera lens that images the pupils, mm.
    """
    for name, value in (
        ("pupil_centre_px", pupil_centre_px),
        ("pixel_pitch_um", pixel_pitch_um),
        ("relay_focal_length_mm", relay_focal_length_mm),
    ):
        if not (math.isfinite(value) and value > 0):
            raise ParameterError(name, f"must be a finite number > 0 (got {value!r})")
    radial_m = math.sqrt(2.0) * pupil_centre_px * pixel_pitch_um * 1e-6
    return math.atan(radial_m / (relay_focal_length_mm * 1e-3))


def pupil_offset_px(
    prism: Prism,
    wavelength_nm: float | np.ndarray,
    reference_wavelength_nm: float,
    pupil_centre_px: float,
    design_wavelength_nm: float,
) -> np.ndarray:
    """Offset of each pupil image along x (and y) from its position at the reference.

    ``d = h (delta(lambda) - delta(lambda_c)) / delta(lambda_d)``, detector px; positive
    means away from the optical axis. The radial offset is ``sqrt(2) |d|``.

    Parameters
    ----------
    prism : Prism
    wavelength_nm : float or numpy.ndarray
        Wavelengths, nm.
    reference_wavelength_nm : float
        Where the pupils are registered on the pixel grid (calibration), nm.
    pupil_centre_px : float
        ``h``: axis-to-pupil-centre distance along x at the design wavelength, px.
    design_wavelength_nm : float
        Wavelength at which the prism gives the layout's deviation, nm.
    """
    delta_d = float(prism.deviation_rad(design_wavelength_nm))
    delta = prism.deviation_rad(wavelength_nm)
    return pupil_centre_px * (delta - float(prism.deviation_rad(reference_wavelength_nm))) / delta_d


def usable_band_nm(
    wavelengths_nm: np.ndarray, offsets_px: np.ndarray, centre_nm: float, limit_px: float = 0.1
) -> tuple[float, float]:
    """Contiguous wavelength range around ``centre_nm`` where ``|offset| <= limit_px``.

    Parameters
    ----------
    wavelengths_nm : numpy.ndarray
        Increasing grid, nm; must contain ``centre_nm`` within its range.
    offsets_px : numpy.ndarray
        Offsets on that grid (zero at ``centre_nm``), px.
    centre_nm : float
    limit_px : float

    Returns
    -------
    tuple of float
        (lower, upper) edges, nm, linearly interpolated at the crossings; a grid end when
        the limit is never crossed on that side.
    """
    lam = np.asarray(wavelengths_nm, dtype=float)
    off = np.abs(np.asarray(offsets_px, dtype=float))
    if not lam[0] <= centre_nm <= lam[-1]:
        raise ParameterError("centre_nm", f"{centre_nm} nm is outside the wavelength grid")
    i0 = int(np.searchsorted(lam, centre_nm))

    def edge(indices: Sequence[int], step: int) -> float:
        for i in indices:
            if off[i] > limit_px:
                j = i - step  # last point inside
                if not 0 <= j < len(lam) or off[j] > limit_px:
                    return float(centre_nm)
                frac = (limit_px - off[j]) / (off[i] - off[j])
                return float(lam[j] + frac * (lam[i] - lam[j]))
        return float(lam[indices[-1]] if len(indices) else centre_nm)

    upper = edge(range(i0, len(lam)), 1)
    lower = edge(range(i0 - 1, -1, -1), -1)
    return lower, upper


def band_pupil_offsets_px(
    prism: Prism,
    sub_wavelengths_nm: Sequence[float],
    reference_wavelength_nm: float,
    pupil_centre_px: float,
    design_wavelength_nm: float,
) -> np.ndarray:
    """Offsets (px) of the sub-wavelengths of a simulation: the extra face tilt of each.

    A thin wrapper of :func:`pupil_offset_px` returning a plain float array, ready for
    ``pupil_offset_px`` of :class:`~soapy_pwfs.optics.polychromatic.PolychromaticPyramid`.
    """
    return np.asarray(
        pupil_offset_px(
            prism,
            np.asarray(sub_wavelengths_nm, dtype=float),
            reference_wavelength_nm,
            pupil_centre_px,
            design_wavelength_nm,
        ),
        dtype=float,
    )
