"""Propagation methods, their kernels, and the per-band modulation numbers (issue 7)."""

from __future__ import annotations

import numpy as np
import pytest

from soapy_pwfs.assembly import config_from_dict
from soapy_pwfs.errors import ConfigError, ParameterError
from soapy_pwfs.optics import kernels as kernel_module
from soapy_pwfs.optics import polychromatic
from soapy_pwfs.optics.bands import FIELD_MARGIN_LAMBDA_OVER_D, band_modulations
from soapy_pwfs.optics.fft import FFTBackend
from soapy_pwfs.optics.geometry import ARCSEC_RAD, make_geometry
from soapy_pwfs.optics.kernels import KernelSet
from soapy_pwfs.optics.polychromatic import PolychromaticPyramid
from soapy_pwfs.optics.pyramid import Pyramid
from tests.helpers import small

METHODS = ("separable", "shifted_mask", "direct")
WAVES = [900.0, 1700.0]


@pytest.fixture(scope="module")
def geometry():
    return make_geometry(12, 2, 4)


def _images(geometry, method: str, kernels: str, threads: int = 1) -> np.ndarray:
    backend = FFTBackend("double", threads=threads, use_pyfftw=False)
    rng = np.random.default_rng(3)
    opd = rng.normal(0.0, 50.0, (2, geometry.n_phase, geometry.n_phase))
    pyr = PolychromaticPyramid(
        WAVES, 2.0, 0.3, geometry, backend=backend, method=method, kernels=kernels,
        pupil_offset_px=[0.3, -0.2],
    )  # fmt: skip
    return pyr.intensities(opd)


def _refusing(name: str):
    def refuse(*args, **kwargs):
        raise RuntimeError(f"{name} kernel called")

    return refuse


@pytest.mark.parametrize("method", METHODS)
def test_every_method_takes_all_its_loops_from_the_chosen_kernels(geometry, monkeypatch, method):
    """kernels="numpy" runs no compiled loop on any method (it used to be ignored on the
    separable path), and gives the compiled loops' images."""
    compiled = _images(geometry, method, "numba", threads=2)
    refusing = KernelSet(*(_refusing(name) for name in KernelSet.__dataclass_fields__))
    monkeypatch.setitem(kernel_module.KERNELS, "numba", refusing)
    with pytest.raises(RuntimeError, match="kernel called"):
        _images(geometry, method, "numba")
    for threads in (1, 2):
        plain = _images(geometry, method, "numpy", threads=threads)
        np.testing.assert_allclose(plain, compiled, rtol=1e-10, atol=1e-15)
        assert np.allclose(plain.sum(axis=(-2, -1)), 1.0, atol=1e-12)


def test_numpy_twins_match_the_compiled_loops():
    rng = np.random.default_rng(4)

    def cplx(*shape):
        return rng.standard_normal(shape) + 1j * rng.standard_normal(shape)

    numba_k, numpy_k = kernel_module.KERNELS["numba"], kernel_module.KERNELS["numpy"]
    rows, mask_y = cplx(3, 8, 8), cplx(4, 8)
    source, point = np.array([2, 0, 2]), np.array([1, 3, 0])
    out_a, out_b = np.zeros((4, 8, 8), complex), np.zeros((4, 8, 8), complex)
    numba_k.fill_column_masked(rows, source, point, mask_y, out_a, 3)
    numpy_k.fill_column_masked(rows, source, point, mask_y, out_b, 3)
    assert np.allclose(out_a, out_b, rtol=1e-14) and not out_b[3].any()
    assert np.allclose(out_b[1], rows[0] * mask_y[3][:, None])

    field = np.array([1, 1, 0])  # two items land on the same field
    acc_a, acc_b = np.ones((2, 4, 4)), np.ones((2, 4, 4))
    numba_k.accumulate_binned_intensity(rows, field, 3, acc_a, 2)
    numpy_k.accumulate_binned_intensity(rows, field, 3, acc_b, 2)
    assert np.allclose(acc_a, acc_b, rtol=1e-14)
    # photon-conserving: each binned field gained the power of its items
    power = np.abs(rows) ** 2
    assert np.isclose(acc_b[1].sum() - 16, power[0].sum() + power[1].sum())

    amp, opd = cplx(5, 5), rng.normal(0, 100, (5, 5))
    grid_a, grid_b = np.full((9, 9), 7 + 0j), np.full((9, 9), 7 + 0j)
    numba_k.write_pupil_field(grid_a, 2, 3, amp, opd, 0.01)
    numpy_k.write_pupil_field(grid_b, 2, 3, amp, opd, 0.01)
    assert np.allclose(grid_a, grid_b, rtol=1e-14)
    assert np.allclose(grid_b[2:7, 3:8], amp * np.exp(0.01j * opd))
    assert (grid_b[:2] == 7).all() and (grid_b[:, :3] == 7).all()  # padding untouched


def test_unknown_kernels_and_method_are_refused(geometry):
    with pytest.raises(ParameterError) as err:
        PolychromaticPyramid(WAVES, 2.0, 0.3, geometry, kernels="cuda")
    assert err.value.parameter == "kernels" and "numba" in str(err.value)
    with pytest.raises(ParameterError) as err:
        PolychromaticPyramid(WAVES, 2.0, 0.3, geometry, method="fourier")
    assert err.value.parameter == "method"


def test_polychromatic_pyramid_builds_one_propagator_for_all_bands(geometry, monkeypatch):
    built = []
    original = polychromatic.PyramidPropagator.__init__

    def counting(self, *args, **kwargs):
        built.append(self)
        original(self, *args, **kwargs)

    monkeypatch.setattr(polychromatic.PyramidPropagator, "__init__", counting)
    backend = FFTBackend("double")
    poly = PolychromaticPyramid(WAVES, 2.0, 0.3, geometry, backend=backend)
    assert len(built) == 1 and all(b.propagator is poly.propagator for b in poly.bands)
    # each band's numbers and PSF are those of a monochromatic pyramid at its wavelength
    opd = np.random.default_rng(5).normal(0, 40, (geometry.n_phase,) * 2)
    for band, w in zip(poly.bands, WAVES, strict=True):
        mono = Pyramid(w, 2.0, 0.3, geometry, backend=backend)
        assert band.wavelength_nm == w
        assert band.modulation_lambda_over_d == mono.modulation_lambda_over_d
        assert band.n_modulation_points == mono.n_modulation_points
        np.testing.assert_array_equal(band.focal_intensity(opd), mono.focal_intensity(opd))


def test_band_modulation_scales_as_one_over_lambda_and_knows_the_field(geometry):
    waves = [500.0, 1700.0]
    a, b = band_modulations(waves, 8.0, 0.08, make_geometry(40, 2, 4))
    assert a.modulation_lambda_over_d / b.modulation_lambda_over_d == pytest.approx(3.4)
    assert a.modulation_lambda_over_d == pytest.approx(6.2056, abs=1e-4)  # the paper's "6"
    assert (a.n_modulation_points, b.n_modulation_points) == (40, 12)
    assert a.max_modulation_lambda_over_d == 40 - FIELD_MARGIN_LAMBDA_OVER_D
    # the limit on sky is the field limit at each band's lambda/D
    lod_arcsec = 500e-9 / 8.0 / ARCSEC_RAD
    assert a.max_modulation_arcsec == pytest.approx(37.0 * lod_arcsec)
    # on the small grid (half-field 12 lambda/D) the limit is 9 lambda/D
    limit = band_modulations([900.0], 2.0, 0.0, geometry)[0].max_modulation_arcsec
    (inside,) = band_modulations([900.0], 2.0, 0.999 * limit, geometry)
    assert inside.fits_field and inside.modulation_lambda_over_d == pytest.approx(8.991)
    (outside,) = band_modulations([900.0], 2.0, 1.01 * limit, geometry, require_fit=False)
    assert not outside.fits_field
    with pytest.raises(ParameterError) as err:
        band_modulations(WAVES, 2.0, 1.01 * limit, geometry)
    assert err.value.parameter == "modulation_arcsec" and "900 nm" in str(err.value)
    assert f"use <= {limit:.3f} arcsec" in str(err.value)
    counts = band_modulations(WAVES, 2.0, 0.3, geometry, 8)
    assert [c.n_modulation_points for c in counts] == [8, 8]
    # 0.3" on 2 m: 3.23 and 1.71 lambda/D; 4 ceil(2 pi r / (4 spacing)) points
    default = band_modulations(WAVES, 2.0, 0.3, geometry)
    assert [c.n_modulation_points for c in default] == [24, 12]
    finer = band_modulations(WAVES, 2.0, 0.3, geometry, spacing_lambda_over_d=0.5)
    assert [c.n_modulation_points for c in finer] == [44, 24]
    with pytest.raises(ParameterError) as err:
        band_modulations(WAVES, 2.0, 0.3, geometry, [4])
    assert err.value.parameter == "n_modulation_points"


def test_config_check_refuses_exactly_what_the_optics_refuse():
    """validate.py asks the same helper as the optics: just inside the limit both
    accept, just outside both refuse with the same numbers."""
    data = small()
    g = make_geometry(16, 2, 4)
    (band,) = band_modulations([1700.0], 2.0, 0.0, g)
    limit = band.max_modulation_arcsec
    ok = config_from_dict(small(wfs={"modulation_arcsec": 0.999 * limit}))
    assert ok.wfs.modulation_arcsec == pytest.approx(0.999 * limit)
    Pyramid(1700.0, 2.0, 0.999 * limit, g)  # the optics build it too
    data = small(wfs={"modulation_arcsec": 1.001 * limit})
    with pytest.raises(ConfigError) as err:
        config_from_dict(data)
    with pytest.raises(ParameterError) as optics_err:
        Pyramid(1700.0, 2.0, 1.001 * limit, g)
    assert err.value.key == "wfs.modulation_arcsec"
    assert optics_err.value.reason in str(err.value)


def test_frame_builder_counts_the_points_the_optics_build():
    """The photon-stream checks count modulation points with the optics' own rule,
    spacing included (they used to ignore wfs.modulation_spacing_lambda_over_d)."""
    from soapy_pwfs.assembly import resolve
    from soapy_pwfs.assembly.build import build_optics
    from soapy_pwfs.interfaces.info import derived_quantities

    plan = resolve(
        config_from_dict(
            small(wfs={"wavelengths_nm": WAVES, "modulation_spacing_lambda_over_d": 0.5})
        )
    )
    _, pyramid = build_optics(plan)
    built = [int(p) for p in pyramid.n_modulation_points]
    assert built == [b.n_modulation_points for b in pyramid.bands]
    assert list(plan.wfs.modulation_points()) == built  # what the stream checks read
    assert [b["modulation_points"] for b in derived_quantities(plan)["bands"]] == built
    assert built == [
        b.n_modulation_points
        for b in band_modulations(WAVES, 2.0, 0.3, pyramid.geometry, spacing_lambda_over_d=0.5)
    ]
