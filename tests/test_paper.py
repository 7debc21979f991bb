"""The paper's figure definitions: every one loads and stays in the unwarned regime; the
quick profile of a sweep runs at tiny size and gives a physical table."""

from __future__ import annotations

import csv
import itertools
from pathlib import Path

import pytest

from soapy_pwfs.assembly import resolve
from soapy_pwfs.errors import ConfigError
from soapy_pwfs.experiments.paper import run_paper_figure
from soapy_pwfs.experiments.paper_definition import (
    config_for,
    load_paper_figure,
    sweep_variants,
)

ROOT = Path(__file__).resolve().parents[1]
DEFINITIONS = sorted((ROOT / "conf" / "paper").glob("*.yaml"))

#: Shrinks a paper definition to seconds: 2 m, 10 px pupils (40 phase px: r0(500 nm)
#: = 2.4 px, as at full size), 30 modes.
TINY = {
    "telescope.diameter_m": 2.0,
    "wfs.detector_pupil_px": 10,
    "wfs.oversampling": 4,
    "dm.n_modes": 30,
    "loop.frames": 150,
    "loop.burn_in_frames": 50,
    "output.save_modal_telemetry": False,
    "output.figures": False,
}


def test_there_is_one_definition_per_paper_figure():
    names = {p.stem.split("_")[0] for p in DEFINITIONS}
    assert names == {"fig1", "fig2", "fig3", "fig4", "fig5", "fig6"}


@pytest.mark.parametrize("path", DEFINITIONS, ids=lambda p: p.stem)
@pytest.mark.parametrize("profile", ["quick", "full"])
def test_every_run_of_every_definition_is_valid_and_unwarned(path, profile):
    fig = load_paper_figure(path, profile)
    if fig.kind == "sweep":
        assert fig.x_values and fig.variants
        for body in sweep_variants(fig).values():
            config = config_for(fig, {k: v for k, v in body.items()})
            assert resolve(config).warnings == (), (path.name, body)
    else:
        assert resolve(config_for(fig)).warnings == ()
    if profile == "full" and fig.kind == "sweep":
        assert fig.seeds == 4  # the paper's four atmospheres


def test_bad_profile_and_kind_are_one_line_errors(tmp_path):
    with pytest.raises(ConfigError) as err:
        load_paper_figure(DEFINITIONS[0], "fast")
    assert "no profile 'fast'" in str(err.value)
    bad = tmp_path / "bad.yaml"
    bad.write_text("kind: movie\n")
    with pytest.raises(ConfigError) as err:
        load_paper_figure(bad)
    assert "kind" in str(err.value)


def test_photon_share_splits_the_total_between_bands(tmp_path):
    definition = tmp_path / "photons.yaml"
    definition.write_text(
        "kind: sweep\nconfig: " + str(ROOT / "conf/mkid_500_1700.yaml") + "\n"
        "x: {key: photometry.photons_per_frame}\n"
        "variants:\n  single-500: {control.scheme: single}\n"
        "  combined: {control.scheme: combined, photon_share: 0.5}\n"
        "profiles:\n  quick: {x: [2000]}\n"
    )
    v = sweep_variants(load_paper_figure(definition, "quick"))
    assert v["single-500@2000"]["photometry.photons_per_frame"] == [2000]
    assert v["combined@2000"]["photometry.photons_per_frame"] == [1000]


@pytest.mark.slow
def test_figure5_is_figure6_on_a_photon_axis_and_costs_nothing_after_3_and_6(tmp_path):
    """Figures 3 and 6 (quick) make every run of figure 5 (quick): it runs nothing, and
    its table puts a two-band scheme at twice the photons of one band."""
    store = tmp_path / "store"
    for name in ("fig3_strehl_vs_magnitude", "fig6_strehl_vs_magnitude_schemes"):
        run_paper_figure(
            ROOT / f"conf/paper/{name}.yaml",
            "quick",
            out=tmp_path / name,
            overrides=TINY,
            store=store,
        )
    lines: list[str] = []
    fig5 = ROOT / "conf/paper/fig5_strehl_vs_photons.yaml"
    paths = run_paper_figure(
        fig5,
        "quick",
        out=tmp_path / "fig5",
        overrides=TINY,
        store=store,
        progress=lines.append,
    )
    assert any("0 to run" in line for line in lines), lines
    with open(paths[0]) as handle:
        rows = {(r["curve"], float(r["x"])): r for r in csv.DictReader(handle)}
    one = float(rows[("single-500", 12.0)]["photons_per_frame_total"])
    two = float(rows[("combined", 12.0)]["photons_per_frame_total"])
    assert two == pytest.approx(2 * one, rel=1e-3)
    # tabulated from the store alone (how results/paper is read), without a sweep folder
    alone = run_paper_figure(
        fig5,
        "quick",
        out=tmp_path / "fig5_alone",
        overrides=TINY,
        store=store,
        tables_only=True,
    )
    assert alone[0].read_text() == paths[0].read_text()
    assert load_paper_figure(fig5, "quick").x_plot == "photons_total"


@pytest.mark.slow
def test_quick_strehl_vs_magnitude_sweep_at_tiny_size(tmp_path):
    path = ROOT / "conf/paper/fig3_strehl_vs_magnitude.yaml"
    fig = load_paper_figure(path, "quick")
    paths = run_paper_figure(path, "quick", out=tmp_path / "fig3", overrides=TINY)
    assert [p.name for p in paths] == ["table.csv", "figure.png"]
    with open(paths[0]) as handle:
        rows = list(csv.DictReader(handle))
    assert len(rows) == len(fig.variants) * len(fig.x_values)
    assert {"curve", "x", "n_seeds", "strehl_mean", "strehl_std"} <= set(rows[0])
    for curve in fig.variants:
        series = sorted(
            (float(r["x"]), float(r["strehl_mean"])) for r in rows if r["curve"] == curve
        )
        strehl = [s for _, s in series]
        assert all(0.0 <= s <= 1.0 for s in strehl)
        # photon noise costs Strehl: no gain towards faint stars, a clear loss at the end
        assert all(b <= a + 0.01 for a, b in itertools.pairwise(strehl)), series
        assert strehl[0] > strehl[-1] + 0.05, (curve, series)
    # resumable: a second call runs nothing and returns the same table
    table = paths[0].read_text()
    again = run_paper_figure(path, "quick", out=tmp_path / "fig3", overrides=TINY)
    assert again[0].read_text() == table
    # the table of finished runs alone (a campaign in progress) is the same table
    partial = run_paper_figure(
        path, "quick", out=tmp_path / "fig3", overrides=TINY, tables_only=True
    )
    assert partial[0].read_text() == table


def test_tables_only_before_any_run_is_a_clear_error(tmp_path):
    path = ROOT / "conf/paper/fig6_strehl_vs_magnitude_schemes.yaml"
    with pytest.raises(ConfigError) as err:
        run_paper_figure(path, "quick", out=tmp_path / "fig6", overrides=TINY, tables_only=True)
    assert "no finished point" in str(err.value)


def test_a_full_profile_runs_every_curve_at_each_magnitude_before_the_next():
    """Cut short, a campaign has every curve over a coarse grid, not some curves only."""
    fig = load_paper_figure(ROOT / "conf/paper/fig3_strehl_vs_magnitude.yaml", "full")
    names = list(sweep_variants(fig))
    n = len(fig.variants)
    first_x = {name.rpartition("@")[2] for name in names[:n]}
    assert len(first_x) == 1 and {name.rpartition("@")[0] for name in names[:n]} == set(
        fig.variants
    )
    assert [float(name.rpartition("@")[2]) for name in names[::n]] == list(fig.x_values)


@pytest.mark.slow
def test_the_full_profiles_share_their_runs_as_the_cost_table_counts():
    """Figure 5's full runs are figure 6's, and figure 6's single bands are figure 3's
    0.08" runs, by fingerprint (the campaign's 320 distinct runs)."""
    from soapy_pwfs.experiments.paper_sweep import paper_sweep_points

    runs = {
        n: paper_sweep_points(load_paper_figure(ROOT / f"conf/paper/{n}.yaml", "full"))
        for n in (
            "fig3_strehl_vs_magnitude",
            "fig5_strehl_vs_photons",
            "fig6_strehl_vs_magnitude_schemes",
        )
    }
    fig3, fig5, fig6 = runs.values()
    assert set(fig5) == set(fig6)
    singles = {fp for fp, (curve, _) in fig6.items() if curve.startswith("single")}
    assert len(singles) == 2 * 10 * 4 and singles <= set(fig3)
    assert len(set(fig3) | set(fig6)) == 320


def test_only_some_curves_of_a_profile(tmp_path):
    path = ROOT / "conf/paper/fig6_strehl_vs_magnitude_schemes.yaml"
    fig = load_paper_figure(path, "full", only_variants=["mmse", "combined"])
    assert list(fig.variants) == ["combined", "mmse"]  # the definition's order
    with pytest.raises(ConfigError) as err:
        load_paper_figure(path, "full", only_variants=["combined", "kalman"])
    assert "--variants" in str(err.value) and "kalman" in str(err.value)


@pytest.mark.slow
def test_several_definitions_in_one_command_are_all_checked_first(tmp_path):
    """``soapy_pwfs paper A B --out D``: D/<name>/<profile> per figure; a bad definition
    anywhere stops the command before the first figure runs."""
    from soapy_pwfs.cli import main

    tiny = [f"--set={k}={v}" for k, v in TINY.items()]
    fig1, fig2 = (ROOT / "conf/paper/fig1_module.yaml", ROOT / "conf/paper/fig2_flux.yaml")
    assert main(["paper", str(fig1), str(tmp_path / "typo.yaml"), "--out", str(tmp_path)]) != 0
    assert not (tmp_path / "fig1_module").exists()
    assert main(["paper", str(fig1), str(fig2), "--out", str(tmp_path), *tiny]) == 0
    for name in ("fig1_module", "fig2_flux"):
        assert (tmp_path / name / "quick" / "table.csv").is_file()
