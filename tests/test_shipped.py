"""The shipped configurations: installed with the package, listed, named, copied."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from soapy_pwfs.errors import ConfigError
from soapy_pwfs.interfaces import shipped

ROOT = Path(__file__).resolve().parents[1]
CONF = ROOT / "conf"


def run_cli(*args, cwd):
    return subprocess.run(
        [sys.executable, "-m", "soapy_pwfs", *args],
        capture_output=True,
        text=True,
        cwd=cwd,
        timeout=300,
    )


def test_every_package_and_conf_folder_is_listed_in_pyproject():
    """Packages are listed by hand (``find`` cannot map conf/): a new subpackage or conf
    subfolder missing from the list would be missing from the wheel."""
    tomllib = pytest.importorskip("tomllib")  # Python >= 3.11
    setuptools = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    listed = set(setuptools["packages"])
    code = {
        ".".join(p.parent.relative_to(ROOT).parts)
        for p in (ROOT / "soapy_pwfs").rglob("__init__.py")
    }
    conf = {"soapy_pwfs._conf"} | {
        f"soapy_pwfs._conf.{d.name}" for d in CONF.iterdir() if d.is_dir() and d.name[0] != "_"
    }
    assert code | conf == listed
    assert setuptools["package-dir"] == {"soapy_pwfs._conf": "conf"}
    assert all(setuptools["package-data"][p] == ["*.yaml"] for p in conf)


def test_the_installed_configurations_are_the_checkouts_conf_folder():
    """One copy: the editable install maps soapy_pwfs._conf onto conf/ itself."""
    assert shipped.shipped_root().resolve() == CONF.resolve()


def test_every_shipped_yaml_is_listed_with_a_one_line_description():
    configs = shipped.shipped_configs()
    files = sorted(p.relative_to(CONF).with_suffix("").as_posix() for p in CONF.rglob("*.yaml"))
    assert sorted(c.name for c in configs) == files
    for c in configs:
        assert c.path.read_text().startswith("# "), c.name
        assert 20 <= len(c.description) <= 88, (c.name, c.description)
        assert not c.description.startswith(("soapy_pwfs ", "python")), c.name
    commands = {c.name: c.command for c in configs}
    assert commands["mkid_500_1700"] == "run" and commands["og/mkid_800_1700"] == "run"
    assert commands["paper/fig3_strehl_vs_magnitude"] == "paper"
    assert commands["soapy/mkid_pwfs"] == "soapy"
    assert commands["dispersion/designs"] == "dispersion"


def test_every_run_configuration_loads(tmp_path):
    from soapy_pwfs.config import load_config

    for c in shipped.shipped_configs():
        if c.command == "run":
            assert load_config(c.path).name, c.name


def test_a_name_resolves_to_the_shipped_file_and_a_path_stays_a_path(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert Path(shipped.resolve_config_argument("mkid_500_1700")) == CONF / "mkid_500_1700.yaml"
    assert (
        Path(shipped.resolve_config_argument("og/mkid_800_1700")) == CONF / "og/mkid_800_1700.yaml"
    )
    own = tmp_path / "mine.yaml"
    own.write_text("name: mine\n")
    assert shipped.resolve_config_argument(str(own)) == str(own)
    # A missing YAML path is the loader's to report ("does not exist").
    assert shipped.resolve_config_argument("nope.yaml") == "nope.yaml"


@pytest.mark.parametrize("local", ["mkid_500_1700", "mkid_500_1700.yaml"])
def test_a_name_that_is_also_a_local_file_is_refused_with_both_named(tmp_path, monkeypatch, local):
    monkeypatch.chdir(tmp_path)
    (tmp_path / local).write_text("name: edited\n")
    with pytest.raises(ConfigError) as err:
        shipped.resolve_config_argument("mkid_500_1700")
    message = str(err.value)
    assert f"local file {local}" in message
    assert "shipped configuration mkid_500_1700" in message and str(CONF) in message
    # The local file is still reachable as a path.
    assert shipped.resolve_config_argument(f"./{local}") == f"./{local}"


def test_a_mistyped_name_suggests_the_closest(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(ConfigError, match="did you mean mkid_500_1700"):
        shipped.resolve_config_argument("mkid_500_170")
    with pytest.raises(ConfigError, match="did you mean paper/fig2_flux"):
        shipped.get_shipped("paper/fig2_flx")


def test_a_configuration_comes_with_its_paper_definitions_and_soapy_twin():
    names = [c.name for c in shipped.companions("mkid_500_1700")]
    papers = sorted(p.stem for p in (CONF / "paper").glob("*.yaml"))
    assert names == [f"paper/{p}" for p in papers] + ["soapy/mkid_pwfs"]
    assert [c.name for c in shipped.companions("paper/fig4_optical_gains")] == ["mkid_500_1700"]
    assert shipped.companions("pwfs_1700") == [] and shipped.companions("soapy/mkid_pwfs") == []


def test_the_soapy_twin_models_the_same_sensor():
    """A Soapy YAML copied as the twin of a native configuration must be that sensor."""
    for native, twins in shipped.SOAPY_TWINS.items():
        ours = yaml.safe_load(shipped.get_shipped(native).path.read_text())
        for twin in twins:
            soapy = yaml.safe_load(shipped.get_shipped(twin).path.read_text())
            wfs = soapy["WFS"][0]
            assert wfs["wavelengths_nm"] == ours["wfs"]["wavelengths_nm"]
            assert wfs["bandwidths_nm"] == ours["wfs"]["bandwidths_nm"]
            assert wfs["amplitude_modulation"] == ours["wfs"]["modulation_arcsec"]
            assert wfs["nxSubaps"] == ours["wfs"]["detector_pupil_px"]
            assert wfs["pupil_separation"] == ours["wfs"]["pupil_separation_px"]
            assert wfs["scheme"] == ours["control"]["scheme"]
            assert wfs["detector"].lower() == ours["detector"]["type"]
            assert wfs["GSMag"] == ours["photometry"]["magnitude"]
            assert wfs["photometry_model"] == ours["photometry"]["model"]
            assert soapy["Telescope"]["telDiam"] == ours["telescope"]["diameter_m"]
            obstruction = soapy["Telescope"]["obsDiam"] / soapy["Telescope"]["telDiam"]
            assert obstruction == pytest.approx(ours["telescope"]["central_obstruction"])
            assert soapy["Atmosphere"]["r0"] == ours["atmosphere"]["r0_500nm_m"]
            assert soapy["DM"][0]["nxActuators"] == ours["dm"]["n_modes"]
            assert 1 / soapy["loopTime"] == ours["loop"]["frame_rate_hz"]


def test_copied_paper_definitions_find_the_copied_base(tmp_path):
    from soapy_pwfs.experiments.paper_definition import load_paper_figure

    written = shipped.copy_shipped("mkid_500_1700", tmp_path / "mine")
    assert written[0] == tmp_path / "mine" / "mkid_500_1700.yaml"
    assert (tmp_path / "mine" / "soapy" / "mkid_pwfs.yaml").read_bytes() == (
        CONF / "soapy" / "mkid_pwfs.yaml"
    ).read_bytes()
    figure = load_paper_figure(
        tmp_path / "mine" / "paper" / "fig3_strehl_vs_magnitude.yaml", "quick"
    )
    assert figure.config_path == (tmp_path / "mine" / "mkid_500_1700.yaml").resolve()


def test_a_copy_never_overwrites_and_a_refused_copy_writes_nothing(tmp_path):
    out = tmp_path / "mine"
    (out / "paper").mkdir(parents=True)
    edited = out / "paper" / "fig2_flux.yaml"
    edited.write_text("# my own edit\n")
    with pytest.raises(ConfigError, match=r"fig2_flux.yaml exists; examples never overwrites"):
        shipped.copy_shipped("mkid_500_1700", out)
    assert edited.read_text() == "# my own edit\n"
    assert sorted(p.name for p in out.rglob("*") if p.is_file()) == ["fig2_flux.yaml"]
    # A file of its own name in the way is refused too, as is an --out that is a file.
    (tmp_path / "file").write_text("")
    with pytest.raises(ConfigError, match="is an existing file, not a folder"):
        shipped.copy_shipped("pwfs_1700", tmp_path / "file")


def test_copy_all_mirrors_conf(tmp_path):
    written = shipped.copy_all_shipped(tmp_path)
    copied = sorted(p.relative_to(tmp_path).as_posix() for p in written)
    assert copied == sorted(p.relative_to(CONF).as_posix() for p in CONF.rglob("*.yaml"))


def cli(capsys, *args) -> tuple[int, str, str]:
    """The command line in this process (no interpreter start): status, stdout, stderr."""
    from soapy_pwfs.cli import main

    status = main(list(args))
    out = capsys.readouterr()
    return status, out.out, out.err


def test_cli_examples_lists_prints_and_copies(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    status, listing, _ = cli(capsys, "examples")
    assert status == 0
    for c in shipped.shipped_configs():
        line = next(row for row in listing.splitlines() if row.split()[:1] == [c.name])
        assert line.split()[1] == c.command and line.endswith(c.description)
    assert cli(capsys, "examples", "pwfs_1700")[1] == (CONF / "pwfs_1700.yaml").read_text()
    status, copied, _ = cli(capsys, "examples", "paper/fig2_flux", "--out", "here")
    assert status == 0
    assert copied.split() == [
        "wrote",
        "here/paper/fig2_flux.yaml",
        "wrote",
        "here/mkid_500_1700.yaml",
    ]
    status, _, err = cli(capsys, "examples", "paper/fig2_flux", "--out", "here")
    assert status == 2 and len(err.strip().splitlines()) == 1 and "never overwrites" in err


@pytest.mark.parametrize(
    "args, message",
    [
        (["examples", "nothing"], "no shipped configuration is named 'nothing'"),
        (["examples", "--out", "x"], "--out: give the NAME"),
        (["examples", "--all"], "--all: needs --out"),
        (["examples", "pwfs_1700", "--all", "--out", "x"], "give no NAME"),
        (["run", "pwfs_170"], "did you mean pwfs_1700"),
        # every command that takes a configuration resolves names
        (["info", "mkid_500_170"], "did you mean mkid_500_1700"),
        (["sweep", "pwfs_170", "--out", "s"], "did you mean pwfs_1700"),
        (["flux", "pwfs_170"], "did you mean pwfs_1700"),
        (["bench", "pwfs_170"], "did you mean pwfs_1700"),
        (["paper", "paper/fig2_flx"], "did you mean paper/fig2_flux"),
        (["soapy", "soapy/mkid_pwf"], "did you mean soapy/mkid_pwfs"),
        (["dispersion", "dispersion/design"], "did you mean dispersion/designs"),
    ],
)
def test_cli_examples_errors_are_one_line_with_status_2(
    tmp_path, monkeypatch, capsys, args, message
):
    monkeypatch.chdir(tmp_path)
    status, _, err = cli(capsys, *args)
    assert status == 2 and message in err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert not any(tmp_path.iterdir())  # refused before anything was written


SMALL_RUN = [
    "--set", "telescope.diameter_m=2", "--set", "wfs.detector_pupil_px=10",
    "--set", "wfs.oversampling=2", "--set", "dm.n_modes=20", "--set", "output.figures=false",
]  # fmt: skip


@pytest.mark.slow
def test_cli_takes_shipped_names_from_any_folder(tmp_path, monkeypatch, capsys):
    """run (a fresh process), info and flux accept a name in a folder without conf/."""
    run = run_cli(
        "run", "mkid_500_1700", "--frames", "6", "--out", "r", *SMALL_RUN,
        "--set", "loop.burn_in_frames=2", cwd=tmp_path,
    )  # fmt: skip
    assert run.returncode == 0, run.stderr
    summary = json.loads((tmp_path / "r" / "summary.json").read_text())
    assert summary["frames"] == 6 and summary["burn_in_frames"] == 2
    resolved = yaml.safe_load((tmp_path / "r" / "config.yaml").read_text())
    assert resolved["name"] == "mkid_500_1700" and resolved["wfs"]["wavelengths_nm"] == [500, 1700]
    monkeypatch.chdir(tmp_path)
    status, info, _ = cli(capsys, "info", "mkid_500_1700", "--json")
    assert status == 0
    assert [b["wavelength_nm"] for b in json.loads(info)["bands"]] == [500.0, 1700.0]
    assert cli(capsys, "flux", "mkid_500_1700", "--out", "f")[0] == 0
    assert (tmp_path / "f" / "magnitude_flux.csv").is_file()
    (tmp_path / "mkid_500_1700.yaml").write_text("name: mine\n")
    status, _, err = cli(capsys, "run", "mkid_500_1700")
    assert status == 2 and "names both the local file mkid_500_1700.yaml" in err


@pytest.mark.slow
def test_a_reader_that_stops_reading_is_not_an_error(tmp_path):
    """``soapy_pwfs examples | head`` ends quietly with status 0, not an internal error."""
    proc = subprocess.Popen(
        [sys.executable, "-m", "soapy_pwfs", "examples"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        cwd=tmp_path,
    )
    proc.stdout.close()  # before the child has imported anything: its first write fails
    _, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 0 and stderr == b""


def test_run_frames_shorter_than_the_burn_in_takes_a_fifth_of_them(tmp_path, monkeypatch, capsys):
    """``run mkid_500_1700 --frames 50`` (burn-in 200 in the file) runs, with a warning;
    an explicit ``--set loop.burn_in_frames`` is kept."""
    monkeypatch.chdir(tmp_path)
    status, _, err = cli(capsys, "run", "mkid_500_1700", "--frames", "10", "--out", "r", *SMALL_RUN)
    assert status == 0, err
    assert "--frames 10 is not more than loop.burn_in_frames (200): the burn-in is 2" in err
    summary = json.loads((tmp_path / "r" / "summary.json").read_text())
    assert summary["frames"] == 10 and summary["burn_in_frames"] == 2
    status, _, err = cli(
        capsys, "run", "mkid_500_1700", "--frames", "10", "--set", "loop.burn_in_frames=10",
        *SMALL_RUN,
    )  # fmt: skip
    assert status == 2 and "loop.burn_in_frames" in err


def test_a_clone_path_outside_the_clone_points_to_the_shipped_name(tmp_path, monkeypatch, capsys):
    """`info conf/pwfs_1700.yaml` from a folder that is not the clone: the error names
    the shipped configuration to run instead."""
    from soapy_pwfs import cli

    monkeypatch.chdir(tmp_path)
    for path, name in [
        ("conf/pwfs_1700.yaml", "pwfs_1700"),
        ("conf/trade/detectors_8m.yaml", "trade/detectors_8m"),
    ]:
        assert cli.main(["info", path]) == 2
        err = capsys.readouterr().err.strip()
        assert err.endswith(f"runs by its name: {name}"), err


def test_examples_onto_a_full_disk_leaves_nothing(tmp_path, monkeypatch, capsys):
    """The disk fills half way through `examples --all`: exit 3 and the folder as it was
    (before: the files copied so far and a 0-byte YAML, which info ran as the defaults)."""
    import soapy_pwfs.runtime.cache
    from soapy_pwfs import cli

    real, calls = soapy_pwfs.runtime.cache.atomic_write_bytes, []

    def fills_up(path, data):
        calls.append(path)
        if len(calls) == 4:
            raise OSError(28, "No space left on device")
        real(path, data)

    monkeypatch.setattr("soapy_pwfs.interfaces.shipped.atomic_write_bytes", fills_up)
    out = tmp_path / "mine"
    out.mkdir()
    (out / "notes.txt").write_text("kept")
    assert cli.main(["examples", "--all", "--out", str(out)]) == 3
    assert "No space left on device" in capsys.readouterr().err
    assert sorted(p.name for p in out.rglob("*")) == ["notes.txt"]


def test_examples_refuses_a_dangling_link_before_copying(tmp_path, capsys):
    from soapy_pwfs import cli

    out = tmp_path / "mine"
    out.mkdir()
    (out / "trade").symlink_to(tmp_path / "gone")
    assert cli.main(["examples", "--all", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "link to nothing" in err and str(out / "trade") in err
    assert sorted(p.name for p in out.iterdir()) == ["trade"]
