"""The N-band study's bookkeeping: equal-flux magnitude shift and paired R differences."""

from __future__ import annotations

import csv

import pytest

from soapy_pwfs.analysis.og_nband_contiguous import collect, equal_flux_shift, summarise


def _sweep(tmp_path, name, rows):
    folder = tmp_path / name
    folder.mkdir()
    with open(folder / "results.csv", "w", newline="") as handle:
        w = csv.DictWriter(
            handle,
            fieldnames=[
                "point_id",
                "variant",
                "photometry.magnitude",
                "seed",
                "long_exposure_strehl",
            ],
        )
        w.writeheader()
        for i, (variant, mag, seed, strehl) in enumerate(rows):
            w.writerow(
                {
                    "point_id": f"{name}{i}",
                    "variant": variant,
                    "photometry.magnitude": mag,
                    "seed": seed,
                    "long_exposure_strehl": strehl,
                }
            )
    return folder


def test_equal_total_flux_shift():
    # N bands of equal flux F_N carry the 2-band total 2 F_2 when F_N = 2 F_2 / N.
    for n in (1, 3, 5):
        assert 10 ** (-0.4 * equal_flux_shift(n)) * n == pytest.approx(2.0)


def test_paired_difference_and_magnitude_mapping(tmp_path):
    d = _sweep(
        tmp_path,
        "nb5",
        [
            ("combined-Rinf", 13.99, 1, 0.80),
            ("combined-Rinf", 13.99, 2, 0.70),
            ("combined-R30", 13.99, 1, 0.78),
            ("combined-R30", 13.99, 2, 0.69),
        ],
    )
    summary = summarise(collect({"5": [d]}))
    r30 = next(e for e in summary if e["variant"] == "combined-R30")
    assert r30["magnitude"] == 13.0
    assert r30["n_atmospheres"] == 2
    assert r30["r30_minus_rinf"] == pytest.approx(-0.015)
    bad = _sweep(tmp_path, "bad", [("combined-Rinf", 13.5, 1, 0.8)])
    with pytest.raises(ValueError, match="2-band-equivalent"):
        collect({"5": [bad]})
