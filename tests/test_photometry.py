"""Physics checks of soapy_pwfs.physics.photometry (magnitude -> photons per WFS frame)."""

from __future__ import annotations

import math

import aotools
import numpy as np
import pytest

from soapy_pwfs.physics.photometric_bands import STANDARD_BANDS, zero_point_photons_s_m2_um
from soapy_pwfs.physics.photometry import (
    collecting_area_m2,
    magnitude_for_photons,
    photons_per_frame,
)
from soapy_pwfs.physics.source_spectrum import MODELS, SpectrumTable

# The paper's telescope: 8 m, 14 % central obstruction, 1 kHz loop.
TELESCOPE = {"diameter_m": 8.0, "central_obstruction": 0.14, "frame_time_s": 1.0e-3}
# The paper's two sensing bands (centres, widths in nm).
BANDS_NM = np.array([500.0, 1700.0])
WIDTHS_NM = np.array([50.0, 100.0])

# Exact SI constants, restated here so the Planck check is independent of the module.
H_J_S = 6.62607015e-34
C_M_S = 299_792_458.0
K_J_K = 1.380649e-23


def _model_kwargs(model: str) -> dict:
    if model == "table":
        wl = np.linspace(300.0, 2500.0, 45)
        return {"spectrum": SpectrumTable(wl, 1.0 + 0.5 * np.sin(wl / 300.0))}
    return {"temperature_k": 6000.0} if model == "blackbody" else {}


# --- zero points -------------------------------------------------------------------------


def test_zero_points_agree_with_published_figures() -> None:
    # facts.md: mag-0 V ~ 1.0e11, H ~ 1.0e10 photons/s/m^2/um (aotools, OOPAO, Bessell).
    assert zero_point_photons_s_m2_um("V") == pytest.approx(1.0e11, rel=0.2)
    assert zero_point_photons_s_m2_um("H") == pytest.approx(1.0e10, rel=0.2)


def test_zero_point_is_jansky_times_photon_constant_over_wavelength() -> None:
    # 1 Jy = 1.51e7 photons/s/m^2 per unit dlambda/lambda => F_nu * 1.51e7 / lambda_um.
    for band in STANDARD_BANDS:
        centre_um, width_um = STANDARD_BANDS[band]
        jansky = aotools.FLUX_DICTIONARY[band][2]
        assert zero_point_photons_s_m2_um(band) == pytest.approx(jansky * 1.51e7 / centre_um)
        # Band-integrated mag-0 flux must equal aotools' own magnitude_to_flux.
        assert zero_point_photons_s_m2_um(band) * width_um == pytest.approx(
            aotools.magnitude_to_flux(0.0, band)
        )


def test_standard_band_table() -> None:
    assert set("VRIJHK") <= set(STANDARD_BANDS)
    assert STANDARD_BANDS["V"] == pytest.approx((0.55, 0.088))
    # Cousins I sits at 0.79 um, not aotools' 1.0 um.
    assert STANDARD_BANDS["I"][0] == pytest.approx(0.79)


# --- geometry and scaling ----------------------------------------------------------------


def test_collecting_area() -> None:
    assert collecting_area_m2(8.0) == pytest.approx(16.0 * math.pi)
    assert collecting_area_m2(8.0, 0.14) == pytest.approx(16.0 * math.pi * (1 - 0.14**2))
    assert collecting_area_m2(8.0, 0.5) == pytest.approx(0.75 * collecting_area_m2(8.0))


@pytest.mark.parametrize("model", MODELS)
def test_five_magnitudes_is_a_factor_100(model: str) -> None:
    kwargs = {**TELESCOPE, **_model_kwargs(model)}
    bright = photons_per_frame(8.0, BANDS_NM, WIDTHS_NM, model=model, **kwargs)
    faint = photons_per_frame(13.0, BANDS_NM, WIDTHS_NM, model=model, **kwargs)
    np.testing.assert_allclose(bright / faint, 100.0, rtol=1e-12)
    odd = photons_per_frame(8.0 + 1.37, BANDS_NM, WIDTHS_NM, model=model, **kwargs)
    np.testing.assert_allclose(odd / bright, 10.0 ** (-0.4 * 1.37), rtol=1e-12)


@pytest.mark.parametrize("model", MODELS)
def test_photons_scale_with_area_and_frame_time(model: str) -> None:
    kw = _model_kwargs(model)
    base = photons_per_frame(
        10.0, BANDS_NM, WIDTHS_NM, model=model, diameter_m=8.0, frame_time_s=1e-3, **kw
    )
    obstructed = photons_per_frame(
        10.0,
        BANDS_NM,
        WIDTHS_NM,
        model=model,
        diameter_m=8.0,
        central_obstruction=0.3,
        frame_time_s=1e-3,
        **kw,
    )
    half_d_long = photons_per_frame(
        10.0, BANDS_NM, WIDTHS_NM, model=model, diameter_m=4.0, frame_time_s=5e-3, **kw
    )
    np.testing.assert_allclose(obstructed / base, 1 - 0.3**2, rtol=1e-12)
    np.testing.assert_allclose(half_d_long / base, 0.25 * 5.0, rtol=1e-12)


def test_per_band_throughput_scales_each_band() -> None:
    full = photons_per_frame(10.0, BANDS_NM, WIDTHS_NM, model="stellar", **TELESCOPE)
    lossy = photons_per_frame(
        10.0, BANDS_NM, WIDTHS_NM, model="stellar", throughput=[0.5, 0.25], **TELESCOPE
    )
    np.testing.assert_allclose(lossy / full, [0.5, 0.25], rtol=1e-12)


# --- equal model (the paper's) -------------------------------------------------------


def test_equal_model_same_flux_in_every_band_and_ignores_widths() -> None:
    photons = photons_per_frame(10.0, [500.0, 1000.0, 1700.0], None, model="equal", **TELESCOPE)
    assert np.all(photons == photons[0])
    with_widths = photons_per_frame(
        10.0, [500.0, 1000.0, 1700.0], [10.0, 200.0, 40.0], model="equal", **TELESCOPE
    )
    np.testing.assert_array_equal(with_widths, photons)


def test_equal_model_absolute_numbers() -> None:
    # V: 3640 Jy * 1.51e7 * 0.16 = 8.79e9 photons/s/m^2; 8 m, 14 % obstructed = 49.28 m^2.
    area = math.pi / 4 * 8.0**2 * (1 - 0.14**2)
    expected_mag0 = 3640 * 1.51e7 * 0.16 * area * 1e-3
    mag0 = photons_per_frame(0.0, 500.0, None, model="equal", **TELESCOPE)
    mag10 = photons_per_frame(10.0, 1700.0, None, model="equal", **TELESCOPE)
    assert mag0[0] == pytest.approx(expected_mag0, rel=1e-12)
    assert mag0[0] == pytest.approx(4.334e8, rel=1e-3)
    assert mag10[0] == pytest.approx(4.334e4, rel=1e-3)


def test_equal_model_reference_band() -> None:
    h_ref = photons_per_frame(10.0, BANDS_NM, None, model="equal", reference_band="H", **TELESCOPE)
    area_s = collecting_area_m2(8.0, 0.14) * 1e-3
    expected = aotools.magnitude_to_flux(10.0, "H") * area_s
    np.testing.assert_allclose(h_ref, expected, rtol=1e-12)


# --- stellar (zero-colour) model -----------------------------------------------------


def test_stellar_model_at_band_centres_uses_zero_points() -> None:
    # The photons of a standard band are the interpolated density integrated over it:
    # its zero point times its width, to within the curvature of the interpolation
    # between neighbouring zero points (B, a local peak of the table, and U and K, at
    # its ends, differ by 6-13 %).
    area_s = collecting_area_m2(8.0, 0.14) * 1e-3
    for band in ("V", "R", "I", "J", "H"):
        centre_um, width_um = STANDARD_BANDS[band]
        photons = photons_per_frame(
            0.0, centre_um * 1e3, width_um * 1e3, model="stellar", **TELESCOPE
        )
        per_um = photons[0] / (area_s * width_um)
        assert per_um == pytest.approx(zero_point_photons_s_m2_um(band), rel=0.03)
        # a band 1 % of the standard width: the density at the centre itself
        narrow = photons_per_frame(
            0.0, centre_um * 1e3, width_um * 10.0, model="stellar", **TELESCOPE
        )
        assert narrow[0] / (area_s * width_um / 100) == pytest.approx(
            zero_point_photons_s_m2_um(band), rel=1e-3
        )
    v_per_um = zero_point_photons_s_m2_um("V")
    h_per_um = zero_point_photons_s_m2_um("H")
    assert v_per_um == pytest.approx(1.0e11, rel=0.2)
    assert h_per_um == pytest.approx(1.0e10, rel=0.2)


def test_stellar_flux_ratio_follows_log_log_zero_point_interpolation() -> None:
    def interpolate(lam_um: float, lo: str, hi: str) -> float:
        (x0, _), (x1, _) = STANDARD_BANDS[lo], STANDARD_BANDS[hi]
        y0, y1 = zero_point_photons_s_m2_um(lo), zero_point_photons_s_m2_um(hi)
        slope = math.log(y1 / y0) / math.log(x1 / x0)
        return y0 * (lam_um / x0) ** slope

    photons = photons_per_frame(10.0, BANDS_NM, [10.0, 10.0], model="stellar", **TELESCOPE)
    # 500 nm lies between B (0.44) and V (0.55); 1700 nm between H (1.60) and K (2.22).
    expected_ratio = interpolate(0.5, "B", "V") / interpolate(1.7, "H", "K")
    # the 10 nm bands integrate the power law: centre x width to O((w/lambda)^2)
    assert photons[0] / photons[1] == pytest.approx(expected_ratio, rel=1e-4)
    # Sanity on the physics: an A0V star gives ~10x more photons/um at 500 nm than 1700 nm.
    assert 8.0 < expected_ratio < 20.0


# --- blackbody model ---------------------------------------------------------------------


def _planck_photon_ratio(lam1_m: float, lam2_m: float, temperature_k: float) -> float:
    def photons(lam: float) -> float:
        return 1.0 / lam**4 / math.expm1(H_J_S * C_M_S / (lam * K_J_K * temperature_k))

    return photons(lam1_m) / photons(lam2_m)


def test_blackbody_colour_hot_blue_cool_red() -> None:
    widths = [10.0, 10.0]  # equal widths: compare photons per unit wavelength
    hot = photons_per_frame(
        10.0, BANDS_NM, widths, model="blackbody", temperature_k=30000.0, **TELESCOPE
    )
    cool = photons_per_frame(
        10.0, BANDS_NM, widths, model="blackbody", temperature_k=3000.0, **TELESCOPE
    )
    assert hot[0] > hot[1]
    assert cool[0] < cool[1]


@pytest.mark.parametrize("temperature_k", [3000.0, 10000.0, 30000.0])
def test_blackbody_is_a_photon_planck_spectrum(temperature_k: float) -> None:
    # Narrow bands: the ratio must follow lambda^-4 / (exp(hc/lambda k T) - 1) (photons),
    # not the lambda^-5 energy spectrum.
    photons = photons_per_frame(
        10.0, BANDS_NM, [0.1, 0.1], model="blackbody", temperature_k=temperature_k, **TELESCOPE
    )
    expected = _planck_photon_ratio(500e-9, 1700e-9, temperature_k)
    assert photons[0] / photons[1] == pytest.approx(expected, rel=1e-5)


@pytest.mark.parametrize("temperature_k", [3000.0, 6000.0, 30000.0])
def test_blackbody_v_band_matches_stellar_and_equal(temperature_k: float) -> None:
    centre_um, width_um = STANDARD_BANDS["V"]
    v_band = ([centre_um * 1e3], [width_um * 1e3])
    blackbody = photons_per_frame(
        12.0, *v_band, model="blackbody", temperature_k=temperature_k, **TELESCOPE
    )
    stellar = photons_per_frame(12.0, *v_band, model="stellar", **TELESCOPE)
    equal = photons_per_frame(12.0, *v_band, model="equal", **TELESCOPE)
    assert blackbody[0] == pytest.approx(stellar[0], rel=0.03)
    assert blackbody[0] == pytest.approx(equal[0], rel=0.03)


# --- inverse -----------------------------------------------------------------------------


def test_magnitude_for_photons_inverts_equal_model() -> None:
    magnitudes = np.array([-2.0, 0.0, 7.5, 10.0, 16.0])
    photons = np.array(
        [
            photons_per_frame(m, 500.0, None, model="equal", throughput=0.6, **TELESCOPE)[0]
            for m in magnitudes
        ]
    )
    recovered = magnitude_for_photons(photons, throughput=0.6, **TELESCOPE)
    np.testing.assert_allclose(recovered, magnitudes, atol=1e-10)
    scalar = magnitude_for_photons(float(photons[3]), throughput=0.6, **TELESCOPE)
    assert isinstance(scalar, float)
    assert scalar == pytest.approx(10.0, abs=1e-10)
    # 100x fewer photons is exactly 5 magnitudes fainter.
    assert magnitude_for_photons(1e3, **TELESCOPE) - magnitude_for_photons(
        1e5, **TELESCOPE
    ) == pytest.approx(5.0, abs=1e-12)


# --- bad input ---------------------------------------------------------------------------


def _call(**overrides: object) -> object:
    args: dict[str, object] = {
        "magnitude": 10.0,
        "band_wavelengths_nm": BANDS_NM,
        "band_widths_nm": WIDTHS_NM,
        "model": "stellar",
        **TELESCOPE,
    }
    args.update(overrides)
    magnitude = args.pop("magnitude")
    wavelengths = args.pop("band_wavelengths_nm")
    widths = args.pop("band_widths_nm")
    return photons_per_frame(magnitude, wavelengths, widths, **args)  # type: ignore[arg-type]


@pytest.mark.parametrize(
    ("overrides", "parameter"),
    [
        ({"magnitude": float("nan")}, "magnitude"),
        ({"magnitude": 36.0}, "magnitude"),
        ({"magnitude": -31.0}, "magnitude"),
        ({"diameter_m": -8.0}, "diameter_m"),
        ({"diameter_m": 0.0}, "diameter_m"),
        ({"central_obstruction": 1.0}, "central_obstruction"),
        ({"central_obstruction": -0.1}, "central_obstruction"),
        ({"frame_time_s": 0.0}, "frame_time_s"),
        ({"throughput": 0.0}, "throughput"),
        ({"throughput": 1.2}, "throughput"),
        ({"throughput": [0.5, 0.5, 0.5]}, "throughput"),
        ({"band_widths_nm": [50.0, 0.0]}, "band_widths_nm"),
        ({"band_widths_nm": -5.0}, "band_widths_nm"),
        ({"band_widths_nm": None}, "band_widths_nm"),
        ({"band_widths_nm": [1200.0, 100.0]}, "band_widths_nm"),
        ({"band_wavelengths_nm": [-500.0], "band_widths_nm": 10.0}, "band_wavelengths_nm"),
        # 300 nm is below U, where the stellar model would have to extrapolate.
        ({"band_wavelengths_nm": [300.0], "band_widths_nm": 10.0}, "band_wavelengths_nm"),
        ({"model": "vega"}, "model"),
        ({"model": "blackbody"}, "temperature_k"),
        ({"model": "blackbody", "temperature_k": -100.0}, "temperature_k"),
        ({"temperature_k": 5000.0}, "temperature_k"),  # not a blackbody
        ({"model": "equal", "reference_band": "Q"}, "reference_band"),
    ],
)
def test_bad_input_names_the_parameter(overrides: dict[str, object], parameter: str) -> None:
    with pytest.raises(ValueError, match=parameter):
        _call(**overrides)


def test_error_messages_say_how_to_fix() -> None:
    with pytest.raises(ValueError, match=r"magnitude.*within \[-30, 35\].*nan"):
        _call(magnitude=float("nan"))
    with pytest.raises(ValueError, match="equal, stellar, blackbody"):
        _call(model="vega")


@pytest.mark.parametrize(
    ("kwargs", "parameter"),
    [
        ({"photons_per_frame": 0.0}, "photons_per_frame"),
        ({"photons_per_frame": [1e3, -1.0]}, "photons_per_frame"),
        ({"photons_per_frame": 1e3, "throughput": 0.0}, "throughput"),
        ({"photons_per_frame": 1e3, "reference_band": "Z"}, "reference_band"),
        ({"photons_per_frame": 1e3, "diameter_m": float("inf")}, "diameter_m"),
    ],
)
def test_magnitude_for_photons_bad_input(kwargs: dict[str, object], parameter: str) -> None:
    args = {**TELESCOPE, **kwargs}
    with pytest.raises(ValueError, match=parameter):
        magnitude_for_photons(**args)  # type: ignore[arg-type]


def test_other_bad_inputs() -> None:
    with pytest.raises(ValueError, match="band"):
        zero_point_photons_s_m2_um("Q")
    with pytest.raises(ValueError, match="central_obstruction"):
        collecting_area_m2(8.0, 1.5)
    with pytest.raises(ValueError, match="diameter_m"):
        collecting_area_m2(-1.0)


def test_stellar_photons_of_a_band_are_the_sum_of_its_halves() -> None:
    # 450-1800 nm: the density falls ~10x and is convex, so centre x width would give
    # the two 675 nm halves 12 % fewer photons than the five 270 nm fifths.
    wide = photons_per_frame(12.0, [787.5, 1462.5], [675.0], model="stellar", **TELESCOPE)
    fifths = photons_per_frame(
        12.0, [585.0, 855.0, 1125.0, 1395.0, 1665.0], [270.0], model="stellar", **TELESCOPE
    )
    whole = photons_per_frame(12.0, [1125.0], [1350.0], model="stellar", **TELESCOPE)
    assert wide.sum() == pytest.approx(fifths.sum(), rel=2e-4)
    assert whole[0] == pytest.approx(fifths.sum(), rel=2e-4)
