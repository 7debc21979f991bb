"""The energy-resolution study: definition checks, the noise-equivalent magnitude gain
and the closed-loop magnitude read-off."""

from __future__ import annotations

import math

import pytest
import yaml

from soapy_pwfs.analysis.energy_resolution import (
    check_study,
    load_study,
    magnitude_at_strehl,
    noise_table,
    variant_overrides,
)
from soapy_pwfs.errors import ConfigError
from tests.helpers import small

BASE_WFS = {
    "wavelengths_nm": [975.0, 1275.0],
    "bandwidths_nm": [300.0],
    "spectral_samples": [2],
    "detector_pupil_px": 16,
    "oversampling": 2,
    "modulation_arcsec": 0.3,
}


def _study(tmp_path, **changes):
    base = small(wfs=BASE_WFS, photometry={"magnitude": 7.0, "model": "stellar"})
    base["dm"] = {"n_modes": 20}
    (tmp_path / "base.yaml").write_text(yaml.safe_dump(base))
    study = {
        "base": "base.yaml",
        "reference": {"detector.type": "ccd", "control.scheme": "summed"},
        "layouts": {
            "bins2": {},
            "bins1": {
                "wfs.wavelengths_nm": [1125.0],
                "wfs.bandwidths_nm": [600.0],
                "wfs.spectral_samples": [4],
            },
        },
        "resolving_powers": [5, float("inf")],
        "schemes": ["combined"],
        "extra": {
            "summed_mkid": {"detector.resolving_power": float("inf"), "control.scheme": "summed"}
        },
        **changes,
    }
    path = tmp_path / "study.yaml"
    path.write_text(yaml.safe_dump(study, sort_keys=False))
    return path


def test_variants_are_every_binning_resolution_and_scheme(tmp_path):
    study = load_study(_study(tmp_path))
    labels = list(variant_overrides(study))
    assert labels == [
        "ccd",
        "bins2_R5_combined",
        "bins2_Rinf_combined",
        "bins1_R5_combined",
        "bins1_Rinf_combined",
        "summed_mkid",
    ]
    assert math.isinf(variant_overrides(study)["bins2_Rinf_combined"]["detector.resolving_power"])


@pytest.mark.parametrize(
    ("changes", "key"),
    [
        ({"resolution": [5]}, "resolution"),
        ({"resolving_powers": [0]}, "resolving_powers"),
        ({"resolving_powers": ["ten"]}, "resolving_powers"),
        ({"loops": {"variants": ["bins3_R5_combined"], "magnitudes": [10]}}, "loops.variants"),
        ({"loops": {"variants": ["ccd"]}}, "loops"),
    ],
)
def test_a_bad_study_is_refused_naming_its_key(tmp_path, changes, key):
    with pytest.raises(ConfigError) as err:
        load_study(_study(tmp_path, **changes))
    assert err.value.key == key


def test_noise_gain_physics(tmp_path, monkeypatch):
    monkeypatch.setenv("SOAPY_PWFS_CACHE", str(tmp_path / "cache"))
    study = load_study(_study(tmp_path))
    bright = {r["variant"]: r for r in noise_table(study, 7.0)}
    faint = {r["variant"]: r for r in noise_table(study, 9.5)}
    for label, row in bright.items():
        # photon noise only: 2.5 magnitudes = 10x fewer photons = 10x the noise variance
        assert faint[label]["noise_nm2"] / row["noise_nm2"] == pytest.approx(10.0, rel=1e-6)
        assert faint[label]["magnitudes_gained"] == pytest.approx(row["magnitudes_gained"])
    # an MKID whose energies are summed back into one image is the CCD
    assert bright["summed_mkid"]["magnitudes_gained"] == pytest.approx(0.0, abs=1e-9)
    assert bright["ccd"]["magnitudes_gained"] == 0.0
    # energy errors move photons between bins: R changes the answer
    assert bright["bins2_R5_combined"]["noise_nm2"] != bright["bins2_Rinf_combined"]["noise_nm2"]
    # the table the command writes carries an integrity record that catches an edit
    import json

    from soapy_pwfs.analysis.energy_resolution import write_noise_table
    from soapy_pwfs.experiments.records import row_problem, write_row

    write_noise_table(list(bright.values()), study, tmp_path / "out", 7.0, write_row)
    stored = json.loads((tmp_path / "out" / "noise_gain.json").read_text())
    assert row_problem(stored) is None
    stored["rows"][1]["magnitudes_gained"] += 0.1
    assert row_problem(stored) is not None
    # a run at another magnitude stopped before its Markdown: the folder's files say
    # which run made each of them (before: a CSV without magnitude beside the old MD)
    import soapy_pwfs.runtime.cache

    real = soapy_pwfs.runtime.cache.atomic_write_text

    def stopped_at_the_markdown(path, text):
        if path.name == "noise_gain.md":
            raise KeyboardInterrupt
        real(path, text)

    monkeypatch.setattr(soapy_pwfs.runtime.cache, "atomic_write_text", stopped_at_the_markdown)
    with pytest.raises(KeyboardInterrupt):
        write_noise_table(list(faint.values()), study, tmp_path / "out", 9.5, write_row)
    monkeypatch.setattr(soapy_pwfs.runtime.cache, "atomic_write_text", real)
    out = tmp_path / "out"
    csv_stamp = (out / "noise_gain.csv").read_text().splitlines()[0]
    md_stamp = (out / "noise_gain.md").read_text().strip().splitlines()[-1]
    json_stamp = json.loads((out / "noise_gain.json").read_text())["rows_stamp"]
    assert "magnitude 9.5" in csv_stamp and "magnitude 7" in md_stamp
    assert json_stamp in csv_stamp and json_stamp not in md_stamp
    assert (out / "noise_gain.csv").read_text().splitlines()[2].startswith("9.5,")


def test_magnitude_at_strehl_interpolates_between_measured_magnitudes():
    curve = {10.0: 0.8, 12.0: 0.6, 14.0: 0.2}
    assert magnitude_at_strehl(curve, 0.7) == pytest.approx(11.0)
    assert magnitude_at_strehl(curve, 0.4) == pytest.approx(13.0)
    assert math.isnan(magnitude_at_strehl(curve, 0.9))


def test_closed_loop_gain_reads_a_shifted_curve_as_its_shift():
    from soapy_pwfs.analysis.energy_resolution import loop_gain_lines, strehl_curves

    def strehl(mag):  # linear: the read-off (linear between magnitudes) is then exact
        return 0.8 - 0.1 * (mag - 15.0)

    rows = []
    for mag in (15.0, 16.0, 17.0, 18.0):
        for seed, wobble in ((1, 0.002), (2, -0.002)):
            rows.append(
                {
                    "variant": "ccd",
                    "photometry.magnitude": mag,
                    "seed": seed,
                    "long_exposure_strehl": strehl(mag) + wobble,
                }
            )
            rows.append(
                {
                    "variant": "mkid",
                    "photometry.magnitude": mag,
                    "seed": seed,
                    "long_exposure_strehl": strehl(mag - 0.5) + wobble,
                }
            )
    curves = strehl_curves(rows)
    assert curves["ccd"][16.0] == pytest.approx(strehl(16.0))  # the mean over seeds
    table = loop_gain_lines(rows)
    mkid = next(line for line in table if line.startswith("| mkid"))
    gains = [float(cell) for cell in mkid.strip("|").split("|")[5:9]]
    # a curve 0.5 magnitudes fainter reads +0.5 where it is measured on both sides
    assert gains[:3] == pytest.approx([0.5, 0.5, 0.5], abs=0.006)
    assert math.isnan(gains[3])  # the CCD's Strehl at 18 is beyond the measured curve


def test_every_loop_configuration_is_checked_before_any_work(tmp_path):
    study = load_study(_study(tmp_path, loops={"variants": ["ccd"], "magnitudes": [8, 99]}))
    check_study(study, 7.0)  # the noise table alone is fine
    with pytest.raises(ConfigError) as err:
        check_study(study, 7.0, loops=True)
    assert err.value.key == "photometry.magnitude"
    with pytest.raises(ConfigError) as err:
        check_study(load_study(_study(tmp_path)), 7.0, loops=True)
    assert err.value.key == "loops"


def test_study_loops_run_as_a_sweep_labelled_by_variant(tmp_path, monkeypatch):
    from soapy_pwfs.analysis.energy_resolution import loop_gain_lines, strehl_curves
    from soapy_pwfs.experiments.energy_resolution_loops import run_loops

    monkeypatch.setenv("SOAPY_PWFS_CACHE", str(tmp_path / "cache"))
    loops = {"variants": ["ccd", "bins2_R5_combined"], "magnitudes": [7, 9], "frames": 8}
    study = load_study(_study(tmp_path, loops=loops))
    rows = run_loops(study, tmp_path / "loops")
    curves = strehl_curves(rows)
    assert set(curves) == {"ccd", "bins2_R5_combined"}
    assert all(set(c) == {7.0, 9.0} for c in curves.values())
    assert all(0.0 < s <= 1.0 for c in curves.values() for s in c.values())
    lines = loop_gain_lines(rows)
    assert lines[2].startswith("| ccd |") and "+0.00" in lines[2]


def test_committed_noise_tables_are_sealed():
    import json
    from pathlib import Path

    from soapy_pwfs.experiments.records import row_problem

    root = Path(__file__).resolve().parents[1] / "results" / "energy_resolution"
    tables = sorted(root.glob("*/noise_gain.json"))
    assert len(tables) == 2
    for path in tables:
        assert row_problem(json.loads(path.read_text())) is None, path
