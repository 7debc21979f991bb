"""The detector trade's noise table: joint reconstruction, equal-noise shifts, resuming."""

from __future__ import annotations

import math

import numpy as np
import pytest
import yaml

from soapy_pwfs import cli
from soapy_pwfs.errors import ConfigError
from soapy_pwfs.experiments import detector_trade, trade_tables
from soapy_pwfs.experiments.detector_trade import joint_variants, layout_variants, load_trade_study
from soapy_pwfs.experiments.trade_tables import equal_noise_magnitude, shift_table
from tests.helpers import small

STUDY = {
    "base": "base.yaml",
    "stars": {"A0": {"photometry.model": "stellar"}},
    "magnitudes": [9, 12],
    "mkid_presets": ["mkid_goal"],
    "reference": "ideal",
    "reference_magnitudes": [12],
    "layouts": {
        "ideal": {"detector": {"type": "mkid"}, "set": {"control.scheme": "weighted"}},
        "mkid": {"detector": {"preset": "MKID"}, "set": {"control.scheme": "weighted"}},
        "emccd": {
            "detector": {"preset": "emccd_ocam2k_like"},
            "set": {
                "wfs.wavelengths_nm": [700],
                "control.scheme": None,
                "control.band_reduction": "summed",
                "control.reconstructor": "weighted",
            },
        },
        "eapd": {
            "detector": {"preset": "eapd_credone_like"},
            "set": {
                "wfs.wavelengths_nm": [1650],
                "control.scheme": None,
                "control.band_reduction": "summed",
                "control.reconstructor": "weighted",
            },
        },
    },
    "joint": {"emccd+eapd": ["emccd", "eapd"]},
}


def _write_study(tmp_path, study=STUDY):
    base = small(wfs={"wavelengths_nm": [700.0, 1650.0]}, dm={"n_modes": 20})
    (tmp_path / "base.yaml").write_text(yaml.safe_dump(base))
    path = tmp_path / "study.yaml"
    path.write_text(yaml.safe_dump(study, sort_keys=False))
    return path


def test_equal_noise_magnitude_of_a_photon_limited_curve():
    """Noise proportional to 1 / photons: 10 ** (0.4 m). Half the noise of the reference
    is reached 2.5 log10(2) magnitudes fainter."""
    mags = np.arange(8.0, 17.0)
    assert equal_noise_magnitude(mags, 10 ** (0.4 * mags), 10 ** (0.4 * 12.0) * 2) == (
        pytest.approx(12.0 + 2.5 * math.log10(2.0))
    )
    assert math.isnan(equal_noise_magnitude(mags, 10 ** (0.4 * mags), 1e-9))


def test_study_expands_the_mkid_presets_and_the_joint_layouts(tmp_path):
    study = load_trade_study(_write_study(tmp_path))
    assert list(layout_variants(study)) == ["ideal", "mkid@mkid_goal", "emccd", "eapd"]
    assert joint_variants(study) == {"emccd+eapd": ["emccd", "eapd"]}


def test_a_key_given_twice_in_a_study_is_refused(tmp_path):
    path = _write_study(tmp_path)
    path.write_text(path.read_text() + "reference: eapd\n")
    with pytest.raises(ConfigError, match="reference"):
        load_trade_study(path)


@pytest.mark.slow
def test_trade_rows_joint_noise_and_resume(tmp_path, monkeypatch, capsys):
    study_path = _write_study(tmp_path)
    out = tmp_path / "out"
    env = {"SOAPY_PWFS_CACHE": str(tmp_path / "cache")}
    for k, v in env.items():
        monkeypatch.setenv(k, v)
    assert cli.main(["trade", str(study_path), "--out", str(out)]) == 0
    data = yaml.safe_load((out / "trade_noise.json").read_text())
    rows = {(r["variant"], r["magnitude"]): r for r in data["rows"]}
    for m in (9.0, 12.0):
        joint = rows[("emccd+eapd", m)]["noise_nm2"]
        # one reconstructor over both sensors has less noise than either alone
        assert joint < min(rows[("emccd", m)]["noise_nm2"], rows[("eapd", m)]["noise_nm2"])
        # fewer photons counted (QE, yield): more noise than the ideal MKID
        assert rows[("mkid@mkid_goal", m)]["noise_nm2"] > rows[("ideal", m)]["noise_nm2"]
    study = load_trade_study(study_path)
    shifts = shift_table(data["rows"], study)
    assert shifts[("ideal", "A0")][12.0] == pytest.approx(0.0, abs=1e-9)
    assert shifts[("mkid@mkid_goal", "A0")][12.0] < 0.0
    # a second run reads every finished row back: nothing is computed again
    calls = []
    monkeypatch.setattr(
        detector_trade, "noise_operating_point", lambda *a, **k: calls.append(a) or {}
    )
    capsys.readouterr()
    assert cli.main(["trade", str(study_path), "--out", str(out)]) == 0
    assert calls == []
    assert "| mkid@mkid_goal | A0 |" in capsys.readouterr().out


def test_a_changed_study_recomputes_its_rows_and_photon_noise_scales(tmp_path, monkeypatch):
    """Rows carry the fingerprint of their configuration: a study whose base changes
    (10 % less light) computes them again, and the ideal photon counter's noise grows
    as 1 / photons exactly."""
    monkeypatch.setenv("SOAPY_PWFS_CACHE", str(tmp_path / "cache"))
    one = {**STUDY, "layouts": {"ideal": STUDY["layouts"]["ideal"]}, "joint": {}}
    out = tmp_path / "out"
    assert cli.main(["trade", str(_write_study(tmp_path, one)), "--out", str(out)]) == 0
    before = yaml.safe_load((out / "trade_noise.json").read_text())["rows"]
    dimmer = {**one, "set": {"photometry.throughput": 0.9}}
    assert cli.main(["trade", str(_write_study(tmp_path, dimmer)), "--out", str(out)]) == 0
    after = yaml.safe_load((out / "trade_noise.json").read_text())["rows"]
    for a, b in zip(before, after, strict=True):
        assert a["fingerprint"] != b["fingerprint"]
        assert b["noise_nm2"] / a["noise_nm2"] == pytest.approx(1 / 0.9, rel=1e-9)


def test_the_shift_s_interpolation_uncertainty_covers_a_bending_curve():
    """A photon-limited curve is straight in log noise: both interpolations agree. A
    curve that bends (read noise: n(m) = a 10^(0.4 m) + b 10^(0.8 m)) sampled 2 mag
    apart: the linear reading misses the true crossing by no more than twice its
    difference from the monotone cubic, which lands nearer the truth."""
    mags = np.arange(8.0, 17.0, 2.0)
    straight = 10 ** (0.4 * mags)
    target = 10 ** (0.4 * 11.3)
    lin = equal_noise_magnitude(mags, straight, target)
    assert equal_noise_magnitude(mags, straight, target, "pchip") == pytest.approx(lin, abs=1e-6)

    def bent(m):
        return 10 ** (0.4 * m) + 1e-6 * 10 ** (0.8 * m)

    truth = 13.1
    lin = equal_noise_magnitude(mags, bent(mags), bent(truth))
    cubic = equal_noise_magnitude(mags, bent(mags), bent(truth), "pchip")
    assert abs(lin - cubic) > 0.01
    assert abs(cubic - truth) < abs(lin - truth) <= 2 * abs(lin - cubic)


def test_shifts_against_another_layout_and_a_floor_never_reached(tmp_path):
    """compare_with counts the shifts from a second layout; a layout whose noise never
    falls to the reference's (a dead-time floor) says so instead of n/a."""
    data = {**STUDY, "reference_magnitudes": [9], "compare_with": ["emccd+eapd"]}
    study = load_trade_study(_write_study(tmp_path, data))
    rows = []
    for mag in (9.0, 12.0):
        photons = 10 ** (-0.4 * mag)
        for variant, noise in (
            ("ideal", 1.0 / photons),
            ("emccd+eapd", 2.0 / photons),
            ("mkid@mkid_goal", 5e6),  # flat: saturated at both magnitudes
        ):
            rows.append({"variant": variant, "star": "A0", "magnitude": mag, "noise_nm2": noise})
    against = shift_table(rows, study, reference="emccd+eapd")
    assert against[("ideal", "A0")][9.0] == pytest.approx(2.5 * math.log10(2.0))
    lines = trade_tables.format_shift_table(rows, study, "emccd+eapd")
    assert "against `emccd+eapd`" in lines[0]
    (goal,) = [line for line in lines if line.startswith("| mkid@mkid_goal")]
    assert "never (floor 5e+06 nm^2)" in goal
    with pytest.raises(ConfigError, match="compare_with"):
        load_trade_study(_write_study(tmp_path, {**STUDY, "compare_with": ["ccd"]}))
