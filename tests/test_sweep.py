"""Sweeps: grid expansion, results written per point, resume skips finished points."""

from __future__ import annotations

import csv

import yaml

from soapy_pwfs.experiments.sweep import expand_grid, run_sweep
from tests.helpers import small


def test_grid_expansion_with_variants_and_seeds():
    points = expand_grid(
        {"photometry.magnitude": [5, 10]},
        {"a": {"control.gain": 0.3}, "b": {"control.gain": 0.5}},
        [1, 2],
    )
    assert len(points) == 8
    assert len({p.point_id for p in points}) == 8
    again = expand_grid(
        {"photometry.magnitude": [5, 10]},
        {"a": {"control.gain": 0.3}, "b": {"control.gain": 0.5}},
        [1, 2],
    )
    assert [p.point_id for p in points] == [p.point_id for p in again]


def test_sweep_writes_each_point_and_resumes(tmp_path):
    cfg = tmp_path / "base.yaml"
    cfg.write_text(yaml.safe_dump(small(loop={"frames": 12, "burn_in_frames": 2})))
    out = tmp_path / "sweep"
    rows = run_sweep(cfg, {"photometry.magnitude": [4.0, 16.0]}, seeds=2, out_dir=out)
    assert len(rows) == 4 and len(list((out / "points").glob("*.json"))) == 4
    with open(out / "results_mean.csv") as handle:
        mean = {
            float(r["photometry.magnitude"]): float(r["strehl_mean"])
            for r in csv.DictReader(handle)
        }
    assert mean[4.0] > mean[16.0]  # a bright star corrects better than a mag-16 one
    # Resume: a finished point is not run again (its file is left untouched).
    stamp = {p.name: p.stat().st_mtime_ns for p in (out / "points").glob("*.json")}
    lines = []
    rows = run_sweep(
        cfg, {"photometry.magnitude": [4.0, 16.0]}, seeds=2, out_dir=out, progress=lines.append
    )
    assert "4 already done, 0 to run" in lines[0]
    assert {p.name: p.stat().st_mtime_ns for p in (out / "points").glob("*.json")} == stamp
    assert len(rows) == 4


def test_sweep_on_a_local_dask_cluster_matches_serial(tmp_path):
    """The Dask scheduler (optional extra) gives the same rows as the serial one."""
    import pytest

    pytest.importorskip("dask.distributed")
    cfg = tmp_path / "base.yaml"
    cfg.write_text(yaml.safe_dump(small(loop={"frames": 10, "burn_in_frames": 2})))
    serial = run_sweep(cfg, {"photometry.magnitude": [6.0]}, seeds=2, out_dir=tmp_path / "s")
    dask_rows = run_sweep(
        cfg, {"photometry.magnitude": [6.0]}, seeds=2, out_dir=tmp_path / "d", scheduler="dask"
    )
    key = lambda r: r["point_id"]  # noqa: E731
    for a, b in zip(sorted(serial, key=key), sorted(dask_rows, key=key), strict=True):
        assert a["point_id"] == b["point_id"]
        # Another process may plan its FFTs differently (FFTW_MEASURE times candidate
        # algorithms): float32 rounding differs, nothing else.
        assert abs(a["long_exposure_strehl"] - b["long_exposure_strehl"]) < 1e-6
