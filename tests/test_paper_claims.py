"""The claims table's readings (benchmarks/paper_claims.py) on synthetic curves whose
answers are known: a magnitude offset, and an equal-photon comparison of curves that
are sampled at different photon counts."""

from __future__ import annotations

import importlib.util
import re
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("paper_claims", ROOT / "benchmarks/paper_claims.py")
claims = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(claims)

MAGS = np.array([8.0, 10, 11, 12, 12.5, 13, 13.5, 14, 14.5, 15])


def strehl(m):
    """A plateau, then a fall beyond magnitude 11."""
    return 0.88 / (1 + np.exp((np.asarray(m) - 13.0) / 0.6))


def test_a_curve_shifted_by_half_a_magnitude_reads_as_half_a_magnitude():
    offset, text = claims._offset(MAGS, strehl(MAGS), MAGS, strehl(MAGS - 0.5), 0.8 * 0.88)
    # linear interpolation between samples half a magnitude apart: a few hundredths
    assert offset == pytest.approx(0.5, abs=0.03), text


def test_equal_photons_interpolates_between_differently_sampled_curves():
    photons = 4.33e8 * 10 ** (-0.4 * MAGS)  # one band at magnitude m
    rows = []
    for m, n in zip(MAGS, photons, strict=True):
        # a two-band sensor at magnitude m has 2n photons; make it exactly as good as a
        # one-band sensor with those photons, i.e. the single curve 0.75 mag fainter
        shift = 2.5 * np.log10(2)
        rows += [
            {"curve": "single-500", "x": m, "strehl_mean": strehl(m), "photons_per_frame_total": n},
            {
                "curve": "single-1700",
                "x": m,
                "strehl_mean": strehl(m) - 0.05,
                "photons_per_frame_total": n,
            },
            {
                "curve": "combined",
                "x": m,
                "strehl_mean": strehl(m - shift),
                "photons_per_frame_total": 2 * n,
            },
        ]
    parts, ok = claims._equal_photons(rows)
    assert ok and parts
    for part in parts:  # at equal photons, combined equals the better band (to interpolation)
        comb, best = (
            float(v) for v in re.findall(r"combined ([0-9.]+) vs best single ([0-9.]+)", part)[0]
        )
        assert abs(comb - best) < 0.02, part
    worse = [
        dict(r, strehl_mean=r["strehl_mean"] - 0.1) if r["curve"] == "combined" else r for r in rows
    ]
    assert claims._equal_photons(worse)[1] is False


def test_a_root_with_figure_6_alone_reads_the_bands_from_its_single_band_curves(tmp_path):
    # results/paper_tuned holds figure 6 only: its single-500 / single-1700 curves are
    # the bands (1700 ahead bright, 500 ahead faint here, crossing at 12)
    table = tmp_path / "fig6_strehl_vs_magnitude_schemes" / "full" / "table.csv"
    table.parent.mkdir(parents=True)
    lines = ["curve,x,n_seeds,strehl_mean"]
    for m in MAGS:
        lines += [
            f"single-500,{m},4,{strehl(m - 1.0) - 0.02}",
            f"single-1700,{m},4,{strehl(m)}",
            f"combined,{m},4,{strehl(m - 2.0)}",
        ]
    table.write_text("\n".join(lines) + "\n")
    rows = {
        name: (ours, verdict) for name, _, ours, verdict in claims.claims(tmp_path, "full", 0.9)
    }
    ours, verdict = rows["1700 nm best bright, 500 nm best faint"]
    assert verdict == "agrees" and "mag 8: 1700 best" in ours and "mag 15: 500 best" in ours
    assert "combined better in both low and high flux" in rows
    assert not any("modulation" in name for name in rows)  # no 0.16" curves in figure 6
