"""The Soapy plug-in inside real soapy 0.15: contract, units, noise, loop and errors.

Every test runs real Soapy (``pip install --no-deps soapy==0.15.0``, see README); the
configurations are the shipped ``conf/soapy/mkid_pwfs.yaml`` scaled down (2 m, 32 phase
px, 40 KL modes) so each loop takes seconds.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

try:
    import soapy
except ImportError as exc:  # loud, not skipped: CI must run these against real Soapy
    raise ImportError(
        "these tests need soapy 0.15.0: use the README test command "
        "(pip install --no-deps soapy==0.15.0 after the test extra)"
    ) from exc

from soapy_pwfs import PolychromaticPyramid as OurPyramid
from soapy_pwfs import cli
from soapy_pwfs import soapy_plugin as sp
from soapy_pwfs.detectors.mkid import MKIDDetector
from soapy_pwfs.families.pyramid import pyramid_sensor
from soapy_pwfs.families.schemes import make_scheme
from soapy_pwfs.optics.geometry import make_geometry

ROOT = Path(__file__).resolve().parents[1]
CONF = ROOT / "conf" / "soapy" / "mkid_pwfs.yaml"

#: The shipped config at test size: D = 2 m (D/r0 = 4 at 1.65 um), 16 detector px per
#: pupil, 40 KL modes, modulation 5.8 lambda/D at 500 nm and 1.7 at 1700 nm.
SMALL = {
    "pupilSize": 32,
    "verbosity": 0,
    "Telescope.telDiam": 2.0,
    "Telescope.obsDiam": 0.28,
    "WFS.0.nxSubaps": 16,
    "WFS.0.amplitude_modulation": 0.3,
    "WFS.0.fftwFlag": "FFTW_ESTIMATE",
    "DM.0.nxActuators": 40,
    "Science.0.pxls": 64,
}


def small_sim(**overrides):
    return sp.load_sim(CONF, {**SMALL, **overrides})


@pytest.fixture(scope="module")
def sim():
    """One initialised Sim at test size (aoinit only)."""
    s = small_sim()
    s.aoinit()
    return s


@pytest.mark.slow
def test_register_resolves_type_from_a_plain_soapy_yaml(sim):
    wfs = sim.wfss[0]
    assert isinstance(wfs, sp.PolychromaticPyramid)
    assert isinstance(wfs, soapy.wfs.wfs.WFS)
    assert soapy.wfs.PolychromaticPyramid is sp.PolychromaticPyramid
    assert soapy.wfs.Pyramid is not sp.Pyramid  # Soapy's own class is left alone
    # the YAML's plug-in keys reached our sensor through Soapy's WfsConfig
    assert sim.config.wfss[0].wavelengths_nm == [500, 1700]
    assert list(wfs.pyramid.wavelengths_nm) == [500, 1700]
    # combined scheme: two bands' slopes; Soapy sized its buffers from n_measurements
    assert wfs.n_measurements == 2 * wfs.sensor.signals.n_slopes
    assert sim.config.sim.totalWfsData == wfs.n_measurements


def _test_screen(n: int) -> np.ndarray:
    y, x = np.mgrid[:n, :n] / n
    return 80 * np.sin(2 * np.pi * (1.5 * x + 0.7 * y)) + 60 * np.cos(4.4 * np.pi * y) + 40 * x


@pytest.mark.slow
def test_plugin_slopes_equal_our_own_pyramid_for_the_same_opd(sim):
    """An nm screen through Soapy's line of sight gives our sensor's slopes (1e-5)."""
    wfs = sim.wfss[0]
    cfg = sim.config.sim
    screen = _test_screen(cfg.scrnSize)  # nm, as Soapy's atmosphere returns it
    plugin = wfs.frame(screen[None].copy(), iMatFrame=True).copy()

    pad, n = cfg.simPad, cfg.pupilSize
    opd_nm = screen[pad : pad + n, pad : pad + n]
    geometry = make_geometry(16, 2, 4)
    ours = OurPyramid([500, 1700], 2.0, 0.3, geometry, pupil=sim.mask[pad : pad + n, pad : pad + n])
    detector = MKIDDetector((geometry.detector_size_px,) * 2, [500, 1700], 1e-3, dead_time_us=0)
    sensor = pyramid_sensor(ours, detector, wfs.photons_per_band, make_scheme("combined", 0, 2))
    expected = sensor.slopes_from_frames(sensor.expected_frames(opd_nm[None]))[0]

    scale = np.abs(expected).max()
    assert scale > 0.05  # the screen is a real, non-linear-regime signal
    np.testing.assert_allclose(plugin, expected, rtol=0, atol=1e-5 * scale)
    # the same OPD read as radians (nm/rad confusion) or with the sign flipped is far off
    wrong_units = sensor.slopes_from_frames(
        sensor.expected_frames((opd_nm * wfs.los.phs2Rad)[None])
    )[0]
    assert np.abs(plugin - wrong_units).max() > 0.3 * scale
    flipped = sensor.slopes_from_frames(sensor.expected_frames(-opd_nm[None]))[0]
    assert np.abs(plugin - flipped).max() > 0.3 * scale


@pytest.mark.slow
def test_interaction_frames_are_noiseless_and_loop_frames_noisy(sim):
    wfs = sim.wfss[0]
    assert sim.config.wfss[0].photonNoise
    a = wfs.frame(None, iMatFrame=True).copy()
    b = wfs.frame(None, iMatFrame=True).copy()
    np.testing.assert_array_equal(a, b)
    np.testing.assert_allclose(a, 0, atol=1e-12)  # flat wavefront = reference
    noisy = wfs.frame(None).copy()
    assert np.std(noisy) > 0
    assert sim.config.wfss[0].photonNoise  # restored after the iMat frames


def _slope_variance(photons: float, frames: int = 300):
    s = small_sim(**{"WFS.0.photons_per_frame": [photons, photons], "DM.0.nxActuators": 3})
    s.aoinit()
    wfs = s.wfss[0]
    stack = np.array([wfs.frame(None).copy() for _ in range(frames)])
    return float(stack.var(axis=0).mean()), wfs


@pytest.mark.slow
def test_photon_noise_slope_variance_scales_as_one_over_flux():
    low, wfs = _slope_variance(2e4)
    high, _ = _slope_variance(8e4)
    assert low / high == pytest.approx(4.0, rel=0.08)
    # and it is the photon-noise level our own sensor model predicts
    predicted = float(np.mean(wfs.sensor.slope_noise_variance()))
    assert low == pytest.approx(predicted, rel=0.1)


def _closed_and_open_loop(frames: int, patch=None, **overrides) -> tuple[float, float]:
    """Long-exposure Strehl closed loop, and open loop on the very same screens."""
    s = small_sim(**overrides)
    s.aoinit()
    if patch is not None:
        patch(s.wfss[0])
    s.makeIMat(forceNew=True)
    open_cam = soapy.scienceinstrument.PSF(s.config, nSci=0, mask=s.mask)
    for _ in range(frames):
        s.loopFrame()
        open_cam.frame(s.scrns, None)
    return float(s.longStrehl[0][frames - 1]), float(open_cam.longExpStrehl)


def _loop_passes(closed: float, opened: float) -> bool:
    return closed > 0.75 and closed > 2.5 * opened


@pytest.mark.slow
def test_closed_loop_in_soapy_beats_open_loop_on_the_same_screens():
    """50 frames at magnitude 8 with photon noise: Strehl 0.90 against 0.27 open loop.

    The margin is one a broken plug-in fails (measured, same screens): OPD read as
    radians (nm/rad confusion) 0.10, slopes sign-flipped in the loop only 0.11, OPD
    2 pi too large 0.41.
    """
    closed, opened = _closed_and_open_loop(50)
    assert _loop_passes(closed, opened), (closed, opened)


@pytest.mark.slow
def test_nm_rad_confusion_would_fail_the_loop_test():
    """The loop criterion above is sharp: the same run reading phase as nm fails it."""

    def rad_as_nm(wfs):
        wfs.opd_nm = lambda los=None: np.asarray(wfs.los.phase, dtype=float)[wfs._crop]

    closed, opened = _closed_and_open_loop(50, patch=rad_as_nm)
    assert not _loop_passes(closed, opened), (closed, opened)


@pytest.mark.parametrize(
    ("scheme", "channels"), [("single", 1), ("summed", 1), ("combined", 2), ("weighted", 2)]
)
def test_schemes_set_the_measurement_vector(scheme, channels):
    s = small_sim(**{"WFS.0.scheme": scheme, "DM.0.nxActuators": 3})
    s.aoinit()
    wfs = s.wfss[0]
    assert wfs.n_measurements == channels * wfs.sensor.signals.n_slopes
    screen = _test_screen(s.config.sim.scrnSize) * 0.2
    slopes = wfs.frame(screen[None].copy(), iMatFrame=True)
    raw = wfs.sensor.slopes_from_frames(wfs.detector_frames)
    if scheme == "weighted":
        # noise-weighted least squares through Soapy's plain MVM: rows scaled by 1/sigma
        sigma = np.sqrt(wfs.sensor.slope_noise_variance())
        np.testing.assert_allclose(slopes, raw / sigma)
        assert not np.allclose(sigma[: len(sigma) // 2].mean(), sigma[len(sigma) // 2 :].mean())
    else:
        np.testing.assert_allclose(slopes, raw)


def _write(tmp_path, edit) -> Path:
    raw = yaml.safe_load(CONF.read_text())
    raw = sp.apply_overrides(raw, SMALL)
    edit(raw)
    path = tmp_path / "soapy.yaml"
    path.write_text(yaml.safe_dump(raw))
    return path


def test_misspelled_plugin_key_is_an_error_naming_it(tmp_path):
    path = _write(tmp_path, lambda raw: raw["WFS"][0].update(dead_time_su=10.0))
    sp.register()
    with pytest.raises(soapy.confParse.ConfigurationError, match="dead_time_su") as info:
        soapy.Sim(str(path))
    assert "dead_time_us" in str(info.value)  # the suggestion
    # Soapy alone keeps silent: another WFS type with the same typo loads fine
    other = _write(tmp_path, lambda raw: raw["WFS"][0].update(type="Pyramid", dead_time_su=1))
    soapy.Sim(str(other))


@pytest.mark.parametrize(
    ("edit", "key"),
    [
        ({"WFS.0.nxSubaps": 15}, "nxSubaps"),
        ({"WFS.0.detector": "CCD"}, "scheme"),  # a CCD cannot keep the bands apart
        ({"WFS.0.scheme": "mmse"}, "scheme"),
        ({"WFS.0.amplitude_modulation": 3.0}, "amplitude_modulation"),
        ({"WFS.0.pupil_separation": 5}, "pupil_separation"),
        ({"WFS.0.propagationMode": "Physical"}, "propagationMode"),
        ({"WFS.0.eReadNoise": 1.0}, "eReadNoise"),
    ],
)
def test_bad_values_name_the_soapy_key(edit, key):
    s = small_sim(**edit)
    with pytest.raises(sp.SoapyPluginError, match=rf"WFS\.0\.{key}"):
        s.aoinit()


def test_soapy_multiprocessing_wfs_mode_is_refused():
    s = small_sim(wfsMP=True)
    with pytest.raises(sp.SoapyPluginError, match="wfsMP"):
        s.aoinit()


def test_loadmodule_route_needs_soapys_typo_worked_around(tmp_path):
    """Soapy's own route: loadModule + type, without register()."""
    path = _write(
        tmp_path,
        lambda raw: raw["WFS"][0].update(
            type="PolychromaticPyramid", loadModule="soapy_pwfs.soapy_plugin", scheme="summed"
        ),
    )
    sp.unregister()
    try:
        s = soapy.Sim(str(path))
        with pytest.raises(soapy.confParse.ConfigurationError, match="No WFS of type"):
            s.aoinit()  # the config.wfsss typo in soapy 0.15.0 simulation.py
        s = soapy.Sim(str(path))
        s.config.wfsss = s.config.wfss  # the documented work-around
        s.aoinit()
        wfs = s.wfss[0]
        assert type(wfs) is sp.PolychromaticPyramid
        # Soapy dropped the plug-in keys, the plug-in read them from the raw YAML
        assert "scheme" not in s.config.wfss[0].__dict__
        assert wfs.plan.scheme.name == "summed"
        assert wfs.n_measurements == wfs.sensor.signals.n_slopes
    finally:
        sp.register()


def test_monochromatic_alias_senses_at_soapys_wavelength():
    s = small_sim(
        **{
            "WFS.0.type": "MonochromaticPyramid",
            "WFS.0.wavelengths_nm": None,
            "WFS.0.bandwidths_nm": None,
        },
    )
    s.aoinit()
    wfs = s.wfss[0]
    assert isinstance(wfs, sp.Pyramid)
    assert list(wfs.pyramid.wavelengths_nm) == pytest.approx([1650.0])
    assert wfs.n_measurements == wfs.sensor.signals.n_slopes


def test_cli_runner_runs_a_soapy_config(capsys):
    from soapy_pwfs.cli import main

    sets = [f"--set={k}={v}" for k, v in SMALL.items()]
    code = main(["soapy", str(CONF), "--frames", "5", "--set=DM.0.nxActuators=10", *sets])
    out = capsys.readouterr().out
    assert code == 0
    assert "long-exposure Strehl" in out
    assert "PolychromaticPyramid" in out


def test_cli_runner_reports_a_misspelled_key(capsys):
    from soapy_pwfs.cli import main

    code = main(["soapy", str(CONF), "--set=WFS.0.sheme=summed"])
    err = capsys.readouterr().err
    assert code == 2
    assert "sheme" in err and "scheme" in err
    # Soapy's own configuration errors are one line too, not a traceback
    sets = [f"--set={k}={v}" for k, v in SMALL.items()]
    code = main(["soapy", str(CONF), *sets, "--set=WFS.0.type=NoSuchWFS"])
    assert code == 2
    assert "No WFS of type NoSuchWFS" in capsys.readouterr().err


def test_conditioning_for_count_zeroes_exactly_that_many():
    rng = np.random.default_rng(3)
    imat = rng.normal(size=(30, 80)) * np.geomspace(1, 1e-3, 30)[:, None]
    rcond = sp.conditioning_for_count(imat, 7)
    s = np.linalg.svd(imat, compute_uv=False)
    assert int(np.sum(s <= rcond * s[0])) == 7
    n, modes = sp.removed_by_conditioning(imat, rcond)
    assert n == 7
    assert set(modes) <= set(range(23, 30))  # the weakest rows
    # Soapy's pinv with that rcond keeps exactly 23 singular values
    cm = np.linalg.pinv(imat, rcond)
    assert np.linalg.matrix_rank(cm, tol=1e-9 * np.abs(cm).max()) == 23


def test_every_plugin_key_is_documented():
    """The plug-in's own keys in docs/soapy.md; every shipped member's keys, which the
    plug-in reads from the member's settings, in docs/configuration.md."""
    from soapy_pwfs.soapy_plugin.members import FAMILIES, member_keys

    text = (ROOT / "docs" / "soapy.md").read_text()
    missing = [k.name for k in sp.PLUGIN_KEYS if f"| `{k.name}` |" not in text]
    assert not missing
    reference = (ROOT / "docs" / "configuration.md").read_text()
    shipped = [
        key
        for section, registry in FAMILIES.items()
        for name in registry.names(builtin_only=True)
        for key in member_keys(section, registry.get(name).Config)
    ]
    assert {k.name for k in shipped} >= {"dead_time_us", "modulation_arcsec", "read_noise_e"}
    assert not [k.our_key for k in shipped if f"`{k.our_key}`" not in reference]
    aliased = {k.soapy for k in shipped if k.use != "plugin"}
    assert aliased == {"amplitude_modulation", "nb_modulation", "pupil_separation",
                       "nxSubaps", "eReadNoise", "photonNoise"}  # fmt: skip
    assert not [name for name in aliased if f"`{name}`" not in text]


@pytest.mark.slow
def test_a_soapy_yaml_with_simname_runs_with_overrides(tmp_path, capsys, caplog):
    """Soapy copies its config into simName/<time>/ in aoinit: the changed YAML must live."""
    import logging

    from soapy_pwfs.cli import main

    data = tmp_path / "soapy_data"
    sets = [f"--set={k}={v}" for k, v in SMALL.items()]
    code = main(["soapy", str(CONF), "--frames", "3", f"--set=simName={data}", *sets])
    assert code == 0, capsys.readouterr().err
    (copied,) = data.glob("*/conf.yaml")
    assert yaml.safe_load(copied.read_text())["nIters"] == 3  # what ran, overrides included
    assert (data / "iMat.fits").is_file()
    # a plain makeIMat() now loads that matrix, as Soapy does: said, not silent
    sim = sp.load_sim(CONF, {**SMALL, "simName": str(data), "nIters": 3})
    sim.aoinit()
    with caplog.at_level(logging.WARNING, logger="soapy_pwfs.soapy_plugin"):
        sim.makeIMat()
    warned = [r.getMessage() for r in caplog.records if r.name == "soapy_pwfs.soapy_plugin"]
    assert len(warned) == 1 and "forceNew=True" in warned[0] and "iMat.fits" in warned[0]


# --- photometry: Soapy's own convention, or ours, never a silent mixture


def _soapy_photons(wfs, sim) -> float:
    """What Soapy's own WFSs count: photometric_zp x pupil area x 10^(-GSMag/2.5) x
    exposureTime (soapy.wfs.shackhartmann.photons_per_mag), times the WFS throughput."""
    from soapy.wfs.shackhartmann import photons_per_mag

    cfg = sim.config
    phase_scale = cfg.tel.telDiam / cfg.sim.pupilSize
    exposure = cfg.wfss[0].exposureTime or cfg.sim.loopTime
    return (
        photons_per_mag(
            cfg.wfss[0].GSMag, wfs.mask, phase_scale, exposure, cfg.wfss[0].photometric_zp
        )
        * cfg.wfss[0].throughput
    )


def test_soapy_photometry_counts_what_soapy_counts():
    s = small_sim(**{"WFS.0.photometry_model": "soapy", "WFS.0.photometric_zp": 3e9})
    s.aoinit()
    wfs = s.wfss[0]
    np.testing.assert_allclose(wfs.photons_per_band, _soapy_photons(wfs, s), rtol=1e-12)
    # the shipped YAML asks for ours (the paper's equal flux from the V-band zero point
    # and the band widths): another number than Soapy's default zero point gives
    ours = small_sim()
    ours.aoinit()
    ratio = ours.wfss[0].photons_per_band / _soapy_photons(ours.wfss[0], ours)
    assert np.all(np.abs(np.log(ratio)) > np.log(1.5)), ratio


def test_a_soapy_zero_point_beside_our_photometry_is_refused():
    s = small_sim(**{"WFS.0.photometry_model": "equal", "WFS.0.photometric_zp": 3e9})
    with pytest.raises(sp.SoapyPluginError, match=r"WFS\.0\.photometric_zp"):
        s.aoinit()


def test_soapy_band_width_feeds_our_photometry_and_a_contradiction_is_refused():
    def photons(**edit):
        model = {"WFS.0.photometry_model": "stellar", "WFS.0.bandwidths_nm": None}
        s = small_sim(**{**model, **edit})
        s.aoinit()
        return s.wfss[0].photons_per_band

    wide = photons(**{"WFS.0.wvlBandWidth": 200.0})
    narrow = photons(**{"WFS.0.wvlBandWidth": 100.0})
    # a stellar spectrum integrated over the band: photons in proportion to the band
    # width, to the curvature of the spectrum across it (3 % over 400-600 nm: B peak)
    np.testing.assert_allclose(wide, 2 * narrow, rtol=0.05)
    assert not np.allclose(wide, narrow, rtol=0.5)
    s = small_sim(**{"WFS.0.wvlBandWidth": 120.0, "WFS.0.bandwidths_nm": [50, 170]})
    with pytest.raises(sp.SoapyPluginError, match=r"WFS\.0\.wvlBandWidth"):
        s.aoinit()


def test_photons_follow_a_gsmag_changed_during_a_run():
    s = small_sim(**{"WFS.0.photometry_model": "soapy", "DM.0.nxActuators": 3})
    s.aoinit()
    wfs = s.wfss[0]
    before = wfs.photons_per_band.copy()
    s.config.wfss[0].GSMag += 2.5
    wfs.frame(None)
    np.testing.assert_allclose(wfs.photons_per_band, before / 10, rtol=1e-12)


def test_dead_time_runs_in_soapy_as_in_the_standalone_sensor():
    """WFS.0.dead_time_us > 0: the plug-in detects each modulation point's photons
    through the sensor (as the standalone loop does); its noiseless frames are the
    sensor's own, and the dead time loses photons."""
    s = small_sim(**{"WFS.0.dead_time_us": 10.0, "WFS.0.photons_per_frame": [4e6, 4e6]})
    s.aoinit()
    wfs = s.wfss[0]
    opd = 40.0 * _test_screen(np.shape(wfs.sensor.optics.pupil)[0])
    wfs.iMat = True
    wfs._exposure[:] = wfs.sensor.photons(opd)
    wfs.readDetectorPlane()
    np.testing.assert_array_equal(wfs.detector_frames, wfs.sensor.expected_frames(opd[None])[0])
    assert wfs.detector_frames.sum() < 0.9 * 8e6 * wfs.detector.pixel_yield
    wfs.iMat = False
    noisy = wfs.frame(None).copy()
    assert np.all(np.isfinite(noisy)) and np.std(noisy) > 0


@pytest.mark.parametrize(
    ("extra", "must_name"),
    [
        (["--frames", "0"], "--frames"),
        (["--frames", "-3"], "--frames"),
        (["--set", "WFS.0.wavelengths_nm=abc", "--frames", "2"], "WFS.0.wavelengths_nm"),
        (["--set", "nIters=many"], "nIters"),
    ],
    ids=["frames-0", "frames-negative", "wavelengths-text", "niters-text"],
)
def test_malformed_soapy_values_are_one_line_errors(extra, must_name, capsys):
    small = [f"--set={key}={value}" for key, value in SMALL.items()]
    assert cli.main(["soapy", str(CONF), *small, *extra]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    errors = [line for line in err if "error" in line]
    assert len(errors) == 1 and must_name in errors[0], err


def test_sampling_warnings_name_soapys_key():
    """The plug-in's sampling is pupilSize / nxSubaps: a warning names pupilSize, with
    the value that satisfies the rule, not soapy_pwfs's wfs.oversampling."""
    from soapy_pwfs.soapy_plugin.translation import in_soapy_terms

    line = "wfs.oversampling: r0(500 nm) = 1.2 phase pixels (< 2). Use wfs.oversampling >= 4."
    out = in_soapy_terms(line, 40)
    assert "wfs.oversampling" not in out
    assert out.startswith("pupilSize / nxSubaps:") and "pupilSize >= 160 (4 x nxSubaps 40)" in out


def test_an_nxsubaps_that_does_not_divide_pupilsize_gets_the_nearest_that_does():
    """nxSubaps 8 on pupilSize 100: 10 divides it and is nearest (before: 50 was offered),
    or a pupilSize that keeps 8."""
    from soapy_pwfs.errors import ConfigError
    from soapy_pwfs.families.pyramid import PyramidMember

    with pytest.raises(ConfigError) as info:
        PyramidMember.soapy_sampling(100, 8)
    assert info.value.key == "wfs.detector_pupil_px"  # named nxSubaps by the plug-in
    assert "nxSubaps: 10" in info.value.reason and "pupilSize: 96" in info.value.reason
    assert PyramidMember.soapy_sampling(100, 10) == {"detector_pupil_px": 10, "oversampling": 10}


def test_a_ccd_without_a_scheme_sums_its_bands():
    """Soapy's own configurations name no scheme: with detector: CCD the plug-in sums
    the bands (the only scheme a CCD has) instead of refusing the default 'combined'."""
    s = small_sim(**{"WFS.0.detector": "CCD", "WFS.0.scheme": None, "DM.0.nxActuators": 3})
    s.aoinit()
    assert s.wfss[0].plan.config.control.scheme == "summed"
