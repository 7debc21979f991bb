"""The source spectrum across the bands: sample weights, band totals and CSV tables."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from soapy_pwfs.config.loader import load_config
from soapy_pwfs.errors import ConfigError, ParameterError
from soapy_pwfs.optics.spectral import SpectralSampling
from soapy_pwfs.physics.photometric_bands import STANDARD_BANDS
from soapy_pwfs.physics.photometry import photons_per_frame
from soapy_pwfs.physics.source_spectrum import (
    SpectrumTable,
    channel_spectra,
    read_spectrum_csv,
    sample_weights,
    spectral_shape,
)
from tests.helpers import photons_for, sample_photons_for, spectral_sampling_for

ROOT = Path(__file__).resolve().parents[1]
TELESCOPE = {"diameter_m": 8.0, "central_obstruction": 0.14, "frame_time_s": 1e-3}


def test_equal_model_is_flat_per_nm_inside_each_band():
    sampling = SpectralSampling.from_bands([500.0, 1700.0], [100.0, 600.0], [4, 3])
    weights = sample_weights(sampling, spectral_shape("equal"))
    np.testing.assert_allclose(weights, [0.25] * 4 + [1 / 3] * 3)


def test_blackbody_weights_follow_planck_across_the_band():
    sampling = SpectralSampling.from_bands([1000.0], [800.0], 4)
    weights = sample_weights(sampling, spectral_shape("blackbody", temperature_k=3000.0))
    # Independent: trapezoid of the photon Planck law n ~ lambda^-4 / (exp(hc/lkT) - 1).
    hc_k = 6.62607015e-34 * 299792458.0 / 1.380649e-23
    integral = []
    for lo, hi in zip(sampling.lower_nm, sampling.upper_nm, strict=True):
        wl = np.linspace(lo, hi, 20001) * 1e-9
        integral.append(np.trapezoid(wl**-4 / np.expm1(hc_k / (wl * 3000.0)), wl))
    np.testing.assert_allclose(weights, np.array(integral) / sum(integral), rtol=1e-6)
    # A 3000 K star peaks (in photons) near 1.2 um: the middle samples carry most.
    assert weights[2] > weights[0]


def test_gauss_legendre_weights_are_the_density_at_the_nodes():
    sampling = SpectralSampling.from_bands([1000.0], [800.0], 5, rule="gauss_legendre")
    shape = spectral_shape("stellar")
    weights = sample_weights(sampling, shape)
    raw = (sampling.upper_nm - sampling.lower_nm) * shape(sampling.wavelengths_nm)
    np.testing.assert_allclose(weights, raw / raw.sum(), rtol=1e-12)


def test_band_totals_do_not_depend_on_the_samples():
    # One sample per band: the band-centre model, nothing changes.
    config = load_config(ROOT / "conf" / "mkid_500_1700.yaml")
    assert spectral_sampling_for(config) is None
    sampled = load_config(ROOT / "conf" / "mkid_500_1700.yaml", {"wfs.spectral_samples": [3, 5]})
    np.testing.assert_array_equal(photons_for(sampled), photons_for(config))
    sampling = spectral_sampling_for(sampled)
    assert sampling.samples_per_band.tolist() == [3, 5]
    np.testing.assert_allclose(np.bincount(sampling.band_of_sample, sampling.weights), 1.0)


def test_spectrum_table_from_csv(tmp_path):
    path = tmp_path / "star.csv"
    path.write_text(
        "# a flat photon spectrum with a bump\nwavelength_nm,photon_flux\n"
        "300,1\n1000,1\n1100,3\n1200,1\n2500,1\n"
    )
    table = read_spectrum_csv(path)
    assert table(1050.0) == pytest.approx(2.0)
    assert table.integral(1000.0, 1200.0)[0] == pytest.approx(400.0)  # exact trapezoid
    # Normalised in V like a blackbody: the V band receives the star's V photons.
    v_centre, v_width = (x * 1e3 for x in STANDARD_BANDS["V"])
    flat = photons_per_frame(8.0, [v_centre], [v_width], model="equal", **TELESCOPE)
    in_v = photons_per_frame(8.0, [v_centre], [v_width], model="table", spectrum=table, **TELESCOPE)
    np.testing.assert_allclose(in_v, flat, rtol=1e-12)
    # A band on the bump collects its excess: 400 photon-flux nm against 200 flat.
    bump = photons_per_frame(8.0, [1100.0], [200.0], model="table", spectrum=table, **TELESCOPE)
    np.testing.assert_allclose(bump / flat, 400.0 / v_width, rtol=1e-12)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("wavelength_nm,photon_flux\n400,1\n500,-1\n2000,1\n", "finite and >= 0"),
        ("wavelength_nm,photon_flux\n400,1\n500,nan\n2000,1\n", "finite and >= 0"),
        ("400,1\n300,1\n2000,1\n", "strictly increasing"),
        ("400,1\n", "at least two rows"),
        ("400,1\n500,x\n", "not two numbers"),
    ],
)
def test_bad_spectrum_tables_are_refused(tmp_path, text, message):
    path = tmp_path / "bad.csv"
    path.write_text(text)
    with pytest.raises(ParameterError, match=message) as info:
        read_spectrum_csv(path)
    assert info.value.parameter == "spectrum_csv"


def test_a_table_must_cover_the_bands_and_the_reference_band(tmp_path):
    path = tmp_path / "ir.csv"
    path.write_text("1000,1\n2000,1\n")
    table = read_spectrum_csv(path)
    with pytest.raises(ParameterError, match="covers 1000-2000 nm") as info:
        photons_per_frame(8.0, [900.0], [100.0], model="table", spectrum=table, **TELESCOPE)
    assert info.value.parameter == "spectrum_csv"
    with pytest.raises(ParameterError, match="J, H") as info:
        photons_per_frame(8.0, [1500.0], [100.0], model="table", spectrum=table, **TELESCOPE)
    assert info.value.parameter == "reference_band"


def test_configuration_errors_name_the_spectrum_key(tmp_path):
    path = tmp_path / "short.csv"
    path.write_text("400,1\n1000,1\n")
    base = ROOT / "conf" / "mkid_500_1700.yaml"
    config = load_config(base, {"photometry.model": "table", "photometry.spectrum_csv": str(path)})
    with pytest.raises(ConfigError) as info:
        photons_for(config)  # 1700 nm is beyond the table
    assert info.value.key == "photometry.spectrum_csv"
    config = load_config(base, {"photometry.model": "table"})
    with pytest.raises(ConfigError, match="required") as info:
        photons_for(config)
    assert info.value.key == "photometry.spectrum_csv"
    config = load_config(base, {"photometry.spectrum_csv": str(path)})
    with pytest.raises(ConfigError, match="model: table") as info:
        photons_for(config)
    assert info.value.key == "photometry.spectrum_csv"


def test_channel_spectra_hold_each_samples_light():
    sampling = SpectralSampling.from_bands([1000.0], [800.0], 2)
    table = SpectrumTable(np.array([500.0, 1500.0]), np.array([0.0, 10.0]))
    edges, cells = channel_spectra(sampling, table, cells_per_sample=4)
    for e, w, lo, hi in zip(edges, cells, sampling.lower_nm, sampling.upper_nm, strict=True):
        assert e[0] == lo and e[-1] == hi and w.sum() == pytest.approx(1.0)
        assert np.all(np.diff(w) > 0)  # a rising spectrum: redder cells hold more
    _, flat_cells = channel_spectra(sampling, None)
    assert all(c.size == 1 for c in flat_cells)


def test_sample_photons_split_the_band_totals():
    config = load_config(
        ROOT / "conf" / "mkid_5band.yaml", {"wfs.spectral_samples": [1, 2, 3, 4, 5]}
    )
    sampling, band, per_sample = sample_photons_for(config)
    np.testing.assert_allclose(np.bincount(sampling.band_of_sample, per_sample), band)
    # The zero-colour star: photons per nm fall to the red inside each band.
    for b in range(1, 5):
        shares = sampling.weights[sampling.band_of_sample == b]
        assert np.all(np.diff(shares) < 0)
