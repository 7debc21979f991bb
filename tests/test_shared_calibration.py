"""One optics pass for configurations that read the same light differently: the matrix
each gets is the one its own calibration measures, bit for bit."""

from __future__ import annotations

import numpy as np
import pytest

from soapy_pwfs.assembly import resolve
from soapy_pwfs.assembly.build import build, calibration_key
from soapy_pwfs.assembly.shared_calibration import calibrate_together, optics_key
from soapy_pwfs.config.loader import config_from_dict
from soapy_pwfs.runtime.cache import DiskCache
from tests.helpers import small

#: Four channels of 150 nm over 900-1500 nm, binned two ways.
TWO_BINS = {"wavelengths_nm": [975.0, 1275.0], "bandwidths_nm": [300.0], "spectral_samples": [2]}
ONE_BIN = {"wavelengths_nm": [1125.0], "bandwidths_nm": [600.0], "spectral_samples": [4]}


def _config(wfs=TWO_BINS, **sections):
    data = small(
        wfs={"detector_pupil_px": 16, "oversampling": 2, "modulation_arcsec": 0.3, **wfs},
        photometry={"magnitude": 7.0, "model": "stellar"},
        **sections,
    )
    data["dm"] = {"n_modes": 20}
    return config_from_dict(data)


VARIANTS = {
    "mkid_R5": lambda: _config(detector={"resolving_power": 5.0}),
    "mkid_Rinf": lambda: _config(detector={"resolving_power": float("inf")}),
    "ccd_summed": lambda: _config(detector={"type": "ccd"}, control={"scheme": "summed"}),
    "mkid_one_bin": lambda: _config(ONE_BIN, detector={"resolving_power": 10.0}),
}


def test_shared_optics_pass_gives_each_configuration_its_own_matrix(tmp_path):
    configs = {name: make() for name, make in VARIANTS.items()}
    keys = {optics_key(resolve(c)) for c in configs.values()}
    assert len(keys) == 1  # the same four channels behind every detector and binning
    assert len({calibration_key(resolve(c)) for c in configs.values()}) == len(configs)

    shared_dir, solo_dir = tmp_path / "shared", tmp_path / "solo"
    lines: list[str] = []
    assert calibrate_together(list(configs.values()), shared_dir, lines.append) == 1
    assert any("one optics pass for 4" in line for line in lines)
    for name, config in configs.items():
        shared = build(config, cache_dir=shared_dir).interaction  # read from the cache
        solo = build(config, cache_dir=solo_dir).interaction  # measured on its own
        assert np.array_equal(shared, solo), name
    # R matters to the matrix: the sharing did not hand one matrix to every member.
    r5 = build(configs["mkid_R5"], cache_dir=shared_dir).interaction
    rinf = build(configs["mkid_Rinf"], cache_dir=shared_dir).interaction
    assert not np.allclose(r5, rinf)
    # A second call finds everything cached and makes no optics pass.
    assert calibrate_together(list(configs.values()), shared_dir) == 0


def test_different_channels_do_not_share_optics():
    a = resolve(_config())
    b = resolve(_config({**TWO_BINS, "spectral_samples": [3]}))
    c = resolve(_config({**TWO_BINS, "modulation_arcsec": 0.25}))
    assert len({optics_key(a), optics_key(b), optics_key(c)}) == 3


def test_dead_time_member_is_calibrated_on_its_own(tmp_path):
    configs = [
        _config(detector={"resolving_power": 5.0}),
        _config(detector={"resolving_power": 5.0, "dead_time_us": 10.0}),
    ]
    calibrate_together(configs, tmp_path)
    for config in configs:
        plan = resolve(config)
        cache = DiskCache(tmp_path, config.numerics.cache)
        assert cache.path("interaction", calibration_key(plan)).exists()
    solo = build(configs[1], cache_dir=tmp_path / "solo").interaction
    assert np.array_equal(build(configs[1], cache_dir=tmp_path).interaction, solo)


def test_sensors_behind_different_optics_are_refused(tmp_path):
    from soapy_pwfs.families.sensor import interaction_matrices

    one = build(_config(), cache_dir=tmp_path)
    two = build(_config(detector={"resolving_power": 5.0}), cache_dir=tmp_path)
    with pytest.raises(ValueError, match="share one optics"):
        interaction_matrices([one.sensor, two.sensor], one.dm.opd_nm, 4, 10.0)


def test_a_sweep_over_energy_resolutions_calibrates_its_optics_once(tmp_path, monkeypatch):
    import yaml

    from soapy_pwfs.experiments.sweep import run_sweep

    monkeypatch.setenv("SOAPY_PWFS_CACHE", str(tmp_path / "cache"))
    data = small(
        wfs={"detector_pupil_px": 16, "oversampling": 2, "modulation_arcsec": 0.3, **TWO_BINS},
        photometry={"magnitude": 7.0, "model": "stellar"},
        loop={"frames": 8, "burn_in_frames": 2},
    )
    data["dm"] = {"n_modes": 20}
    cfg = tmp_path / "base.yaml"
    cfg.write_text(yaml.safe_dump(data))
    lines: list[str] = []
    rows = run_sweep(
        cfg,
        {"detector.resolving_power": [5.0, 30.0, float("inf")]},
        seeds=1,
        out_dir=tmp_path / "sweep",
        progress=lines.append,
    )
    assert len(rows) == 3
    assert sum("one optics pass for 3 configurations" in line for line in lines) == 1


def test_all_channel_normalisation_divides_each_bin_by_the_whole_frame(tmp_path):
    """``wfs.normalisation: all_channels``: the same slopes as global on the mean
    frames (so the same calibration), each bin normalised by all bins' photons."""
    from soapy_pwfs.optics.slopes import SlopeComputer

    base = build(_config(detector={"resolving_power": float("inf")}), cache_dir=tmp_path)
    geometry, valid = base.sensor.signals.geometry, base.sensor.signals.valid
    frames = base.sensor.reference_frames  # (bin, y, x), the two bins' mean counts
    glob, every = SlopeComputer(geometry, valid), SlopeComputer(geometry, valid, "all_channels")
    glob.set_reference(frames)
    every.set_reference(frames)
    rng = np.random.default_rng(3)
    aberrated = base.sensor.expected_frames(rng.normal(0, 30, (1, 32, 32)) * base.pupil)[0]
    np.testing.assert_allclose(every(aberrated), glob(aberrated), rtol=0.02, atol=1e-9)
    # a bin that lost half its photons keeps its slopes under the global normalisation
    # (it divides by its own flux) but halves them under all_channels, whose
    # normaliser is the whole frame's flux times the bin's reference share
    dimmed = frames.copy()  # the reference frames: their bins hold the reference shares
    dimmed[1] *= 0.5
    n = glob.n_slopes
    np.testing.assert_allclose(glob.raw(dimmed)[1], glob.raw(frames)[1], rtol=1e-9)
    raw_every = every.raw(dimmed)[1]
    share = every.channel_share
    expected = every.raw(frames)[1] * 0.5 / (share[0] + 0.5 * share[1])
    np.testing.assert_allclose(raw_every, expected, rtol=1e-9)
    assert raw_every.shape == (n,)
    # one channel: all_channels is global, bit for bit
    one, one_glob = SlopeComputer(geometry, valid, "all_channels"), SlopeComputer(geometry, valid)
    one.set_reference(frames[:1])
    one_glob.set_reference(frames[:1])
    assert np.array_equal(one(aberrated[:1]), one_glob(aberrated[:1]))
