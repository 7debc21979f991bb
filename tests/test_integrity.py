"""No table that lies (issue 22, family 2): result rows carry integrity records, and a
sweep's rows say what ran.

A flipped digit in a sweep point or in a stored run of ``results/paper/store`` used to
change a published number without a word; now the row's record no longer matches, the
row is reported by name and recomputed (or, for ``--tables-only``, reported and left
out). Rows written before records existed are read and flagged.
"""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

import pytest
import yaml

from soapy_pwfs.config import config_from_dict
from soapy_pwfs.config.loader import apply_override, config_to_dict, read_config_mapping
from soapy_pwfs.experiments import sweep as sweep_module
from soapy_pwfs.experiments.paper import run_paper_figure
from soapy_pwfs.experiments.paper_definition import load_paper_figure, sweep_variants
from soapy_pwfs.experiments.paper_sweep import paper_sweep_points
from soapy_pwfs.experiments.sweep import run_sweep
from soapy_pwfs.experiments.sweep_grid import expand_grid
from soapy_pwfs.experiments.sweep_point import fingerprint, point_config
from soapy_pwfs.experiments.sweep_store import seal_store
from tests.helpers import small

#: The integrity record of a row and the flag of a row written without one.
RECORD_KEY, UNSEALED = "integrity", "no integrity record"


def row_problem(row: dict) -> str | None:
    from soapy_pwfs.experiments.records import row_problem as problem

    return problem(row)


ROOT = Path(__file__).resolve().parents[1]
STORE = ROOT / "results" / "paper" / "store"
FIG6 = ROOT / "conf" / "paper" / "fig6_strehl_vs_magnitude_schemes.yaml"


def _config(tmp_path) -> Path:
    path = tmp_path / "base.yaml"
    data = small(loop={"frames": 30, "burn_in_frames": 10}, numerics={"fft_planner": "estimate"})
    path.write_text(yaml.safe_dump(data))
    return path


def _flip_a_digit(path: Path, key: str) -> tuple[float, float]:
    """Change one digit of ``key``'s number in a row file; returns (old, new) values."""
    text = path.read_text()
    match = re.search(rf'"{key}": (-?[0-9.]+(?:e-?[0-9]+)?)', text)
    number = match.group(1)
    at = next(i for i in range(len(number) - 1, -1, -1) if number[i].isdigit())
    digit = str((int(number[at]) + 1) % 10)
    changed = number[:at] + digit + number[at + 1 :]
    path.write_text(text[: match.start(1)] + changed + text[match.end(1) :])
    return float(number), float(changed)


def test_a_flipped_digit_in_a_point_file_is_reported_and_recomputed(tmp_path):
    cfg, out = _config(tmp_path), tmp_path / "sweep"
    (first,) = run_sweep(cfg, {}, seeds=1, out_dir=out)
    (path,) = (out / "points").glob("*.json")
    true, lie = _flip_a_digit(path, "long_exposure_strehl")
    assert lie != true
    lines: list[str] = []
    (row,) = run_sweep(cfg, {}, seeds=1, out_dir=out, progress=lines.append)
    damaged = [line for line in lines if path.name in line]
    assert len(damaged) == 1 and "integrity record" in damaged[0]
    assert "0 already done, 1 to run" in " ".join(lines)
    assert row["long_exposure_strehl"] == first["long_exposure_strehl"] == true
    assert row_problem(json.loads(path.read_text())) is None  # rewritten, sealed


def test_a_damaged_stored_run_is_reported_and_recomputed_not_reused(tmp_path):
    cfg, store = _config(tmp_path), tmp_path / "store"
    (first,) = run_sweep(cfg, {}, seeds=1, out_dir=tmp_path / "a", store=store)
    (path,) = store.glob("*.json")
    _flip_a_digit(path, "residual_rms_nm")
    lines: list[str] = []
    (row,) = run_sweep(cfg, {}, seeds=1, out_dir=tmp_path / "b", store=store, progress=lines.append)
    damaged = [line for line in lines if path.name in line]
    assert len(damaged) == 1 and "damaged stored run" in damaged[0]
    assert "1 to run" in " ".join(lines)  # recomputed, not taken from the store
    assert row["residual_rms_nm"] == first["residual_rms_nm"]
    assert row_problem(json.loads(path.read_text())) is None  # the store is repaired


def _committed_store_copy(tmp_path) -> Path:
    copy = tmp_path / "store"
    shutil.copytree(STORE, copy)
    return copy


def _fig6_rows(tmp_path, store: Path, lines: list[str]) -> list[dict]:
    import csv

    out = tmp_path / "fig6"
    run_paper_figure(FIG6, "full", out=out, store=store, tables_only=True, progress=lines.append)
    with open(out / "full" / "table.csv") as handle:
        return list(csv.DictReader(handle))


def test_paper_tables_report_a_damaged_stored_run_instead_of_skipping_it(tmp_path):
    store = _committed_store_copy(tmp_path)
    fig = load_paper_figure(FIG6, "full")
    fp, (curve, config) = next(iter(paper_sweep_points(fig).items()))
    _flip_a_digit(store / f"{fp}.json", "long_exposure_strehl")
    lines: list[str] = []
    rows = _fig6_rows(tmp_path, store, lines)
    named = [line for line in lines if f"{fp}.json" in line]
    assert len(named) == 1 and "not tabulated" in named[0], lines
    x = float(config.photometry.magnitude)
    (cell,) = [r for r in rows if r["curve"] == curve and float(r["x"]) == x]
    assert int(cell["n_seeds"]) == fig.seeds - 1  # left out, and the table says so


def test_a_row_without_a_record_is_read_and_flagged(tmp_path):
    store = _committed_store_copy(tmp_path)
    fig = load_paper_figure(FIG6, "full")
    fp = next(iter(paper_sweep_points(fig)))
    row = json.loads((store / f"{fp}.json").read_text())
    row.pop(RECORD_KEY, None)  # as written before records existed
    (store / f"{fp}.json").write_text(json.dumps(row, indent=1))
    lines: list[str] = []
    rows = _fig6_rows(tmp_path, store, lines)
    notes = [line for line in lines if UNSEALED in line]
    assert len(notes) == 1 and "1 stored run(s)" in notes[0]
    assert all(int(r["n_seeds"]) == fig.seeds for r in rows)  # still tabulated


def test_every_committed_stored_run_is_sealed_and_only_the_record_was_added():
    from soapy_pwfs.experiments.records import row_text

    paths = sorted(STORE.glob("*.json"))
    assert len(paths) >= 320
    paths += sorted((ROOT / "results" / "paper_tuned" / "store").glob("*.json"))
    paths += sorted((ROOT / "results" / "paper_tuned" / "og_store").glob("*.json"))
    for path in paths:
        text = path.read_text()
        row = json.loads(text)
        assert row_problem(row) is None, path.name
        del row[RECORD_KEY]
        assert row_text(row) == text, path.name  # the old layout plus the record
        assert path.stem == row["fingerprint"]


def test_the_record_covers_every_value_and_survives_the_json_round_trip():
    from soapy_pwfs.experiments.records import sealed

    row = {"a": 0.1 + 0.2, "b": [1, 2.5, None], "c": {"inf": float("inf")}, "s": "x"}
    record = sealed(row)
    assert row_problem(json.loads(json.dumps(record))) is None
    for key, value in (("a", 0.30000000000000003 + 1e-16), ("b", [1, 2.5]), ("s", "y")):
        assert row_problem({**record, key: value}) is not None
    assert row_problem(row) == UNSEALED


def test_seal_store_seals_old_rows_and_refuses_a_row_whose_fingerprint_lies(tmp_path):
    store = tmp_path / "store"
    store.mkdir()
    for path in sorted(STORE.glob("*.json"))[:3]:
        row = json.loads(path.read_text())
        row.pop(RECORD_KEY, None)
        (store / path.name).write_text(json.dumps(row, indent=1))
    liar = sorted(store.glob("*.json"))[0]
    row = json.loads(liar.read_text())
    row["config"]["control"]["gain"] = 0.5  # its fingerprint no longer hashes its config
    liar.write_text(json.dumps(row, indent=1))
    n_sealed, already, refused = seal_store(store)
    assert (n_sealed, already, len(refused)) == (2, 0, 1)
    assert refused[0].startswith(liar.name)
    assert row_problem(json.loads(liar.read_text())) == UNSEALED  # left as it was


def test_every_paper_grid_value_holds_in_the_configuration_that_runs():
    """The backstop of ``run_sweep`` never refuses the shipped figures."""
    from soapy_pwfs.experiments.sweep_grid import override_mismatch

    for path in sorted((ROOT / "conf" / "paper").glob("*.yaml")):
        spec = yaml.safe_load(path.read_text())
        if spec.get("kind") != "sweep":
            continue
        for profile in spec["profiles"]:
            fig = load_paper_figure(path, profile)
            base = read_config_mapping(fig.config_path)
            for key, value in fig.overrides.items():
                apply_override(base, key, value)
            for point in expand_grid({}, sweep_variants(fig), [1]):
                resolved = config_to_dict(point_config(base, point, fig.frames))
                assert override_mismatch(resolved, point.overrides) is None, (path, point)


def test_the_backstop_names_a_grid_value_the_run_would_not_use():
    from soapy_pwfs.experiments.sweep_grid import override_mismatch

    config = config_from_dict(small())
    resolved = config_to_dict(config)
    assert override_mismatch(resolved, (("photometry.magnitude", 5),)) is None
    assert override_mismatch(resolved, (("wfs.wavelengths_nm", [1700]),)) is None
    lost = override_mismatch(resolved, (("loop.frames", 99),))
    assert lost == ("loop.frames", 99, config.loop.frames)


def test_a_large_grid_reports_its_size_and_validation_progress(tmp_path, monkeypatch):
    monkeypatch.setattr(sweep_module, "REPORT_POINTS", 4)
    lines: list[str] = []
    with pytest.raises(KeyboardInterrupt):  # stop once validated: no point needs to run

        def stop(*args, **kwargs):
            raise KeyboardInterrupt

        monkeypatch.setattr(sweep_module, "run_serial", stop)
        run_sweep(
            _config(tmp_path),
            {"control.gain": [0.2, 0.3, 0.4]},
            seeds=2,
            out_dir=tmp_path / "s",
            progress=lines.append,
        )
    assert lines[0].startswith("sweep: 6 points; validating")
    assert "validated 6/6 configurations" in " ".join(lines)


def test_fingerprints_of_sealed_runs_are_those_of_their_configurations():
    for path in sorted(STORE.glob("*.json"))[:20]:
        row = json.loads(path.read_text())
        assert fingerprint(config_from_dict(row["config"])) == row["fingerprint"]
