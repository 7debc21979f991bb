"""Fixed against tuned curves: runs are paired by sensor, scheme, magnitude and seed."""

from __future__ import annotations

import json

from soapy_pwfs.analysis.tuned_comparison import band_difference, paired, plot, read_store


def write_row(folder, name, bands, scheme, magnitude, seed, strehl, **control):
    config = {
        "wfs": {"wavelengths_nm": bands, "modulation_arcsec": 0.08},
        "control": {"scheme": scheme, **control},
        "photometry": {"magnitude": magnitude},
    }
    row = {"config": config, "seed": seed, "long_exposure_strehl": strehl}
    (folder / f"{name}.json").write_text(json.dumps(row))


def test_tuned_runs_pair_with_the_fixed_run_of_the_same_atmosphere(tmp_path):
    fixed, tuned = tmp_path / "fixed", tmp_path / "tuned"
    fixed.mkdir()
    tuned.mkdir()
    for seed, (f500, f1700, t500, t1700) in enumerate(
        [(0.80, 0.70, 0.81, 0.83), (0.79, 0.69, 0.80, 0.82)], start=1
    ):
        write_row(fixed, f"a{seed}", [500], "single", 14.0, seed, f500)
        write_row(fixed, f"b{seed}", [1700], "single", 14.0, seed, f1700)
        write_row(tuned, f"a{seed}", [500], "single", 14.0, seed, t500, modal_gains="optimized")
        write_row(tuned, f"b{seed}", [1700], "single", 14.0, seed, t1700)
    # neither an OG-compensated run nor another modulation is one of the curves
    write_row(
        tuned, "og", [500, 1700], "combined", 14.0, 1, 0.5, optical_gain_compensation="integrator"
    )
    write_row(tuned, "mod", [500], "single", 14.0, 3, 0.1)
    (tuned / "mod.json").write_text((tuned / "mod.json").read_text().replace("0.08", "0.16"))
    f, t = read_store(fixed), read_store(tuned)
    assert len(t) == 4
    pairs = paired(f, t)
    assert pairs["single-500"][14.0] == [(0.80, 0.81), (0.79, 0.80)]
    assert band_difference(f)[14.0] == [0.70 - 0.80, 0.69 - 0.79]  # fixed: 500 ahead
    assert all(d > 0 for d in band_difference(t)[14.0])  # tuned: 1700 ahead
    assert plot(fixed, tuned, tmp_path / "fig.png").stat().st_size > 0
