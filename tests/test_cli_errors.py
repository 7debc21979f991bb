"""A property of the whole command line: every bad input is one line, exit 2, no traceback.

Each case builds its bad input in a temporary folder and names what the error line
must mention (the key, option or path to fix). Cases run in-process through
``cli.main`` (fast); building components is made to fail the test, so every error is
also proven to come before any computation.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import yaml

from soapy_pwfs import cli
from tests.helpers import small


def _write(path, text):
    path.write_text(text)
    return str(path)


def _paper(name: str) -> str:
    return str(Path(__file__).resolve().parents[1] / "conf" / "paper" / f"{name}.yaml")


def good(tmp):
    return _write(
        tmp / "good.yaml", yaml.safe_dump(small(loop={"frames": 20, "burn_in_frames": 5}))
    )


def fake_run(tmp, name="run", modes=False, telemetry=True, summary=True):
    """A folder shaped like a run folder (no simulation needed)."""
    run = tmp / name
    run.mkdir()
    if telemetry:
        arrays = {"strehl": np.full(30, 0.5), "residual_rms_nm": np.full(30, 100.0)}
        if modes:
            arrays["true_modes_nm"] = np.ones((30, 4))
            arrays["measured_modes_nm"] = np.ones((30, 4))
        np.savez(run / "telemetry.npz", **arrays)
    if summary:
        (run / "summary.json").write_text(json.dumps({"long_exposure_strehl": 0.5}))
    return str(run)


def odd_series(tmp, strehl):
    """A run folder whose ``strehl`` array is not one number per frame."""
    run = fake_run(tmp)
    np.savez(Path(run) / "telemetry.npz", strehl=strehl, residual_rms_nm=np.full(30, 100.0))
    return run


def damaged_npz(tmp):
    run = fake_run(tmp)
    data = (tmp / "run" / "telemetry.npz").read_bytes()
    (tmp / "run" / "telemetry.npz").write_bytes(data[: len(data) // 2])
    return run


def bad_summary(tmp):
    run = fake_run(tmp)
    (tmp / "run" / "summary.json").write_text("{oops")
    return run


def _file(tmp, name="afile"):
    return _write(tmp / name, "not a folder\n")


def _nonempty(tmp):
    (tmp / "mine").mkdir()
    (tmp / "mine" / "thesis.tex").write_text("precious")
    return str(tmp / "mine")


# (id, argv builder, text the error line must contain)
CASES = [
    # configuration files
    ("config-missing", lambda t: ["info", str(t / "nope.yaml")], "does not exist"),
    ("config-directory", lambda t: ["info", str(t)], "is a directory"),
    ("config-yaml-list", lambda t: ["info", _write(t / "l.yaml", "- 1\n- 2\n")], "mapping"),
    ("config-yaml-scalar", lambda t: ["info", _write(t / "s.yaml", "42\n")], "mapping"),
    (
        "config-binary",
        lambda t: (
            ["info", str(t / "b.yaml")] if (t / "b.yaml").write_bytes(b"\x00\x01\xff") else []
        ),
        "binary",
    ),
    (
        "config-not-utf8",
        lambda t: (
            ["info", str(t / "u.yaml")]
            if (t / "u.yaml").write_bytes("name: caf\u00e9\n".encode("latin-1"))
            else []
        ),
        "UTF-8",
    ),
    ("config-bad-yaml", lambda t: ["info", _write(t / "y.yaml", "wfs: [1, 2\n")], "not valid YAML"),
    (
        "config-typo-key",
        lambda t: ["info", _write(t / "k.yaml", "wfs:\n  modulation_arcsecs: 0.08\n")],
        "wfs.modulation_arcsec'",
    ),
    ("config-unknown-section", lambda t: ["info", _write(t / "x.yaml", "wfss: {}\n")], "wfss"),
    ("config-empty", lambda t: ["info", _write(t / "e.yaml", "")], "holds no YAML document"),
    (
        "config-comments-only",
        lambda t: ["info", _write(t / "c.yaml", "# a file cut short\n")],
        "holds no YAML document",
    ),
    (
        "config-raw-control-character",
        lambda t: ["info", _write(t / "r.yaml", "name: a\nwfs:\x1b[2J {}\n")],
        "control character",
    ),
    (
        "config-escape-sequence-in-a-key",
        lambda t: ["info", _write(t / "q.yaml", '"wfs\\e[2J": {}\n')],
        "wfs\\x1b[2J",
    ),
    (
        "config-name-too-many-bytes",
        lambda t: ["run", _write(t / "n.yaml", "name: " + "\u00e9" * 150 + "\n"), "--frames", "5"],
        "bytes in UTF-8",
    ),
    (
        "config-units-in-value",
        lambda t: ["info", _write(t / "m.yaml", "telescope:\n  diameter_m: 8 m\n")],
        "telescope.diameter_m",
    ),
    ("config-section-scalar", lambda t: ["info", _write(t / "w.yaml", "wfs: 3\n")], "wfs"),
    (
        "config-negative",
        lambda t: ["info", _write(t / "n.yaml", "telescope:\n  diameter_m: -1\n")],
        "telescope.diameter_m",
    ),
    (
        "config-choice-typo",
        lambda t: ["info", _write(t / "c.yaml", "detector:\n  type: mkd\n")],
        "detector.type",
    ),
    ("run-config-list", lambda t: ["run", _write(t / "l.yaml", "[1, 2]\n")], "mapping"),
    # overrides
    ("set-no-equals", lambda t: ["info", good(t), "--set", "photometry.magnitude"], "--set"),
    ("set-empty-key", lambda t: ["info", good(t), "--set", "=3"], "--set"),
    ("set-empty-part", lambda t: ["info", good(t), "--set", "wfs..x=1"], "--set"),
    (
        "set-bad-yaml",
        lambda t: ["info", good(t), "--set", "wfs.modulation_arcsec=[1,"],
        "wfs.modulation_arcsec",
    ),
    ("set-unknown-key", lambda t: ["info", good(t), "--set", "wfs.nope=1"], "wfs.nope"),
    ("set-not-a-section", lambda t: ["info", good(t), "--set", "loop.frames.x=1"], "loop.frames"),
    (
        "set-word-for-number",
        lambda t: ["info", good(t), "--set", "photometry.magnitude=bright"],
        "photometry.magnitude",
    ),
    ("set-float-for-int", lambda t: ["info", good(t), "--set", "loop.frames=1.5"], "loop.frames"),
    (
        "set-out-of-bounds",
        lambda t: ["info", good(t), "--set", "photometry.magnitude=99"],
        "photometry.magnitude",
    ),
    (
        "set-tiny-float-bound",
        lambda t: ["info", good(t), "--set", "telescope.diameter_m=-1e-6"],
        "telescope.diameter_m",
    ),
    # run arguments and output folder
    (
        "run-setup-memory",
        lambda t: ["run", good(t), "--set", "wfs.oversampling=2000"],
        "wfs.oversampling: the set-up needs about",
    ),
    (
        "calibrate-setup-memory",
        lambda t: ["calibrate", good(t), "--set", "wfs.detector_pupil_px=20000"],
        "wfs.detector_pupil_px: the set-up needs about",
    ),
    (
        "run-photons-beyond-drawable",
        lambda t: ["run", good(t), "--set", "photometry.photons_per_frame=[1e30]"],
        "photometry.photons_per_frame",
    ),
    (
        "run-magnitude-beyond-drawable",
        lambda t: ["run", good(t), "--set", "photometry.magnitude=-30"],
        "photometry.magnitude",
    ),
    ("run-frames-zero", lambda t: ["run", good(t), "--frames", "0"], "loop.frames"),
    ("run-frames-negative", lambda t: ["run", good(t), "--frames", "-3"], "loop.frames"),
    ("run-frames-word", lambda t: ["run", good(t), "--frames", "abc"], "--frames"),
    ("run-frames-absurd", lambda t: ["run", good(t), "--frames", "100000000000"], "loop.frames"),
    ("run-seed-word", lambda t: ["run", good(t), "--seed", "x"], "--seed"),
    ("run-out-is-file", lambda t: ["run", good(t), "--out", _file(t)], "--out"),
    ("run-out-under-file", lambda t: ["run", good(t), "--out", _file(t) + "/run"], "--out"),
    ("run-out-unwritable", lambda t: ["run", good(t), "--out", "/proc/soapy_run"], "--out"),
    ("run-out-not-a-run-folder", lambda t: ["run", good(t), "--out", _nonempty(t)], "--out"),
    ("run-no-config", lambda t: ["run"], "config"),
    ("unknown-command", lambda t: ["fly"], "fly"),
    ("unknown-option", lambda t: ["run", good(t), "--fast"], "--fast"),
    # dispersion, soapy and paper commands
    ("dispersion-missing-config", lambda t: ["dispersion", str(t / "no.yaml")], "no.yaml"),
    (
        "dispersion-given-a-simulation-config",
        lambda t: ["dispersion", good(t), "--out", str(t / "d")],
        "conf/dispersion/designs.yaml",
    ),
    (
        "dispersion-out-unwritable",
        lambda t: ["dispersion", "dispersion/designs", "--out", "/proc/soapy_disp"],
        "--out: cannot write",
    ),
    (
        "paper-tables-only-out-unwritable",
        lambda t: [
            "paper",
            _paper("fig3_strehl_vs_magnitude"),
            "--tables-only",
            "--out",
            "/proc/soapy_paper",
        ],
        "--out: cannot write",
    ),
    (
        "paper-store-unwritable",
        lambda t: [
            "paper",
            _paper("fig3_strehl_vs_magnitude"),
            "--store",
            "/proc/soapy_store",
            "--out",
            str(t / "p"),
        ],
        "--store: cannot write",
    ),
    ("soapy-missing-config", lambda t: ["soapy", str(t / "no.yaml")], "no.yaml"),
    ("paper-missing-definition", lambda t: ["paper", str(t / "no.yaml")], "no.yaml"),
    (
        "paper-given-a-simulation-config",
        lambda t: ["paper", good(t), "--out", str(t / "p")],
        "kind",
    ),
    (
        "paper-variants-with-two-definitions",
        lambda t: [
            "paper",
            _paper("fig3_strehl_vs_magnitude"),
            _paper("fig6_strehl_vs_magnitude_schemes"),
            "--variants",
            "combined",
            "--out",
            str(t / "p"),
        ],
        "--variants",
    ),
    (
        "paper-variant-not-a-curve",
        lambda t: [
            "paper",
            _paper("fig6_strehl_vs_magnitude_schemes"),
            "--variants",
            "kalman",
            "--out",
            str(t / "p"),
        ],
        "kalman",
    ),
    (
        "paper-store-is-a-file",
        lambda t: [
            "paper",
            _paper("fig6_strehl_vs_magnitude_schemes"),
            "--store",
            _file(t),
            "--out",
            str(t / "p"),
        ],
        "--store",
    ),
    # sweeps
    (
        "sweep-missing-config",
        lambda t: ["sweep", str(t / "no.yaml"), "--out", str(t / "s")],
        "no.yaml",
    ),
    (
        "sweep-seeds-zero",
        lambda t: ["sweep", good(t), "--out", str(t / "s"), "--seeds", "0"],
        "--seeds",
    ),
    (
        "sweep-unknown-scheduler",
        lambda t: ["sweep", good(t), "--out", str(t / "s"), "--scheduler", "gpu"],
        "--scheduler",
    ),
    (
        "sweep-param-no-values",
        lambda t: ["sweep", good(t), "--out", str(t / "s"), "--param", "photometry.magnitude"],
        "--param",
    ),
    (
        "sweep-param-typo",
        lambda t: ["sweep", good(t), "--out", str(t / "s"), "--param", "photometry.magnitudes=1,2"],
        "photometry.magnitudes",
    ),
    (
        "sweep-param-empty-value",
        lambda t: ["sweep", good(t), "--out", str(t / "s"), "--param", "photometry.magnitude=1,,2"],
        "photometry.magnitude",
    ),
    (
        "sweep-param-twice",
        lambda t: [
            "sweep",
            good(t),
            "--out",
            str(t / "s"),
            "--param",
            "control.gain=0.3",
            "--param",
            "control.gain=0.5",
        ],
        "twice",
    ),
    (
        "sweep-set-unknown-key",
        lambda t: ["sweep", good(t), "--out", str(t / "s"), "--set", "wfs.nope=1"],
        "wfs.nope",
    ),
    (
        "sweep-variant-no-colon",
        lambda t: ["sweep", good(t), "--out", str(t / "s"), "--variant", "fast"],
        "--variant",
    ),
    (
        "sweep-variant-typo",
        lambda t: ["sweep", good(t), "--out", str(t / "s"), "--variant", "a:control.gainn=0.3"],
        "control.gainn",
    ),
    ("sweep-out-is-file", lambda t: ["sweep", good(t), "--out", _file(t)], "--out"),
    (
        "sweep-frames-zero",
        lambda t: ["sweep", good(t), "--out", str(t / "s"), "--frames", "0"],
        "--frames",
    ),
    # plot and gains on run folders
    ("plot-missing-folder", lambda t: ["plot", str(t / "none")], "none"),
    ("plot-no-telemetry", lambda t: ["plot", fake_run(t, telemetry=False)], "telemetry.npz"),
    ("plot-no-summary", lambda t: ["plot", fake_run(t, summary=False)], "summary.json"),
    ("plot-damaged-telemetry", lambda t: ["plot", damaged_npz(t)], "telemetry.npz"),
    ("plot-text-strehl", lambda t: ["plot", odd_series(t, np.array(["a", "b"]))], "'strehl'"),
    ("plot-nan-strehl", lambda t: ["plot", odd_series(t, np.full(30, np.nan))], "no finite"),
    ("plot-0d-strehl", lambda t: ["plot", odd_series(t, np.array(0.5))], "'strehl'"),
    ("plot-mismatched-series", lambda t: ["plot", odd_series(t, np.full(7, 0.5))], "frames"),
    (
        "plot-summary-not-json",
        lambda t: ["plot", bad_summary(t)],
        "summary.json",
    ),
    ("plot-smooth-zero", lambda t: ["plot", fake_run(t), "--smooth", "0"], "--smooth"),
    ("plot-out-bad-suffix", lambda t: ["plot", fake_run(t), "--out", str(t / "a.txt")], "--out"),
    ("plot-out-under-file", lambda t: ["plot", fake_run(t), "--out", _file(t) + "/a.png"], "--out"),
    ("gains-missing-folder", lambda t: ["gains", str(t / "none")], "none"),
    ("gains-no-modal-telemetry", lambda t: ["gains", fake_run(t)], "save_modal_telemetry"),
    (
        "gains-negative-mode",
        lambda t: ["gains", fake_run(t, modes=True), "--modes", "-1"],
        "--modes",
    ),
    ("gains-damaged-telemetry", lambda t: ["gains", damaged_npz(t)], "telemetry.npz"),
    # flux, bench, cache
    ("flux-out-is-file", lambda t: ["flux", good(t), "--out", _file(t)], "--out"),
    (
        "flux-bad-config",
        lambda t: ["flux", _write(t / "f.yaml", "photometry: {magnitude: x}\n")],
        "photometry.magnitude",
    ),
    ("bench-missing-config", lambda t: ["bench", str(t / "no.yaml")], "no.yaml"),
    ("bench-out-under-file", lambda t: ["bench", "--out", _file(t) + "/b.json"], "--out"),
    ("bench-out-bad-suffix", lambda t: ["bench", "--out", str(t / "b.txt")], "--out"),
]


# --- issue 22: bounded input, strict YAML, non-finite numbers, what ran, outputs -----


def _good_text() -> str:
    return yaml.safe_dump(small(loop={"frames": 20, "burn_in_frames": 5}))


def _alias_bomb(levels: int = 9) -> str:
    """A 0.3 kB flow list whose aliases expand to 10**levels values."""
    items = ["&a0 [x, x, x, x, x, x, x, x, x, x]"]
    for i in range(1, levels):
        items.append(f"&a{i} [" + ", ".join([f"*a{i - 1}"] * 10) + "]")
    return "[" + ", ".join(items) + "]"


def _closed_port() -> int:
    import socket

    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]  # closed again when the block ends


def _folder(tmp, name: str) -> str:
    (tmp / name).mkdir()
    return str(tmp / name)


def _foreign_folder(tmp):
    (tmp / "mine").mkdir()
    (tmp / "mine" / "results.csv").write_text("my,own\n1,2\n")
    return str(tmp / "mine")


def modal_run(tmp, damage: str = "crc"):
    """A run folder for ``gains`` whose modal telemetry is damaged."""
    run = tmp / "modal"
    run.mkdir()
    true = np.full((30, 4), 1234.5)
    measured = np.full((30, 3 if damage == "shape" else 4), 1234.5)
    arrays = {"strehl": np.full(30, 0.5), "residual_rms_nm": np.full(30, 100.0)}
    np.savez(run / "telemetry.npz", **arrays, true_modes_nm=true, measured_modes_nm=measured)
    summary = {"burn_in_frames": 5, "wavelengths_nm": [1700.0], "long_exposure_strehl": 0.5}
    (run / "summary.json").write_text(json.dumps(summary))
    if damage == "crc":  # one flipped bit inside true_modes_nm's data
        data = bytearray((run / "telemetry.npz").read_bytes())
        at = data.find(np.float64(1234.5).tobytes() * 8)
        data[at + 3] ^= 0x10
        (run / "telemetry.npz").write_bytes(bytes(data))
    return str(run)


def _soapy_without(tmp, section: str) -> str:
    conf = Path(__file__).resolve().parents[1] / "conf" / "soapy" / "mkid_pwfs.yaml"
    raw = yaml.safe_load(conf.read_text())
    del raw[section]
    return _write(tmp / "soapy.yaml", yaml.safe_dump(raw))


def _paper_named(tmp, name: str) -> str:
    spec = yaml.safe_load(Path(_paper("fig3_strehl_vs_magnitude")).read_text())
    spec["config"] = str(
        (Path(_paper("fig3_strehl_vs_magnitude")).parent / spec["config"]).resolve()
    )
    spec["name"] = name
    return _write(tmp / "fig.yaml", yaml.safe_dump(spec))


def _sweep(t, *extra):
    return ["sweep", good(t), "--out", str(t / "s"), "--no-figures", *extra]


CASES_ISSUE_22 = [
    # strict YAML: duplicates, size, aliases (family 2 and 4)
    (
        "config-duplicate-key",
        lambda t: ["info", _write(t / "d.yaml", _good_text() + "seed: 4\nseed: 5\n")],
        "seed",
    ),
    (
        "config-duplicate-section",
        lambda t: ["info", _write(t / "d.yaml", _good_text() + "loop: {frames: 30}\n")],
        "loop: section given twice",
    ),
    (
        "config-duplicate-nested-key",
        lambda t: ["info", _write(t / "d.yaml", "wfs:\n  oversampling: 2\n  oversampling: 4\n")],
        "wfs.oversampling",
    ),
    (
        "config-alias-bomb",
        lambda t: ["info", _write(t / "b.yaml", f"name: {_alias_bomb()}\n")],
        "alias",
    ),
    (
        "config-recursive-alias",
        lambda t: ["info", _write(t / "r.yaml", "name: &a [*a]\n")],
        "recursive",
    ),
    (
        "config-too-large",
        lambda t: ["info", _write(t / "big.yaml", "# " + "x" * 1_500_000 + "\n")],
        "MiB",
    ),
    (
        "config-too-many-values",
        lambda t: ["info", _write(t / "v.yaml", "dm: {n_modes: [" + "1," * 150_000 + "1]}\n")],
        "YAML values",
    ),
    ("set-alias-bomb", lambda t: ["info", good(t), "--set", f"name={_alias_bomb()}"], "name"),
    # non-finite and overflowing numbers (family 5)
    ("set-frames-inf", lambda t: ["info", good(t), "--set", "loop.frames=.inf"], "loop.frames"),
    ("set-frames-nan", lambda t: ["info", good(t), "--set", "loop.frames=.nan"], "loop.frames"),
    ("set-modes-1e400", lambda t: ["info", good(t), "--set", "dm.n_modes=1e400"], "dm.n_modes"),
    (
        "config-seed-inf",
        lambda t: ["info", _write(t / "s.yaml", _good_text() + "seed: .inf\n")],
        "seed",
    ),
    (
        "config-frames-401-digits",
        lambda t: ["info", _write(t / "f.yaml", "loop: {frames: 1" + "0" * 400 + "}\n")],
        "loop.frames",
    ),
    ("run-frames-inf", lambda t: ["run", good(t), "--set", "loop.frames=.inf"], "loop.frames"),
    ("sweep-param-frames-inf", lambda t: _sweep(t, "--param", "loop.frames=.inf"), "loop.frames"),
    ("sweep-set-seed-inf", lambda t: _sweep(t, "--set", "seed=.inf"), "seed"),
    (
        "set-diameter-inf",
        lambda t: ["info", good(t), "--set", "telescope.diameter_m=.inf"],
        "telescope.diameter_m",
    ),
    (
        "set-modulation-inf",
        lambda t: ["info", good(t), "--set", "wfs.modulation_arcsec=1e400"],
        "wfs.modulation_arcsec",
    ),
    # info and run read the same checks: run refused these at build, info took them
    (
        "info-L0-inf",
        lambda t: ["info", good(t), "--set", "atmosphere.L0_m=.inf"],
        "atmosphere.L0_m",
    ),
    ("run-L0-inf", lambda t: ["run", good(t), "--set", "atmosphere.L0_m=.inf"], "atmosphere.L0_m"),
    (
        "run-wind-inf",
        lambda t: [
            "run",
            good(t),
            "--set",
            "atmosphere.layers=[{fraction: 1.0, wind_speed_m_s: .inf}]",
        ],
        "wind_speed_m_s",
    ),
    # outputs (family 1 and "also")
    ("run-name-traversal", lambda t: ["run", good(t), "--set", "name=../../x"], "name"),
    ("run-name-separator", lambda t: ["run", good(t), "--set", "name=a/b"], "name"),
    (
        "paper-name-traversal",
        lambda t: ["paper", _paper_named(t, "../../x"), "--out", str(t / "p")],
        "name",
    ),
    (
        "run-photon-table-is-a-folder",
        lambda t: [
            "run",
            good(t),
            "--out",
            str(t / "r"),
            "--set",
            "frame_builder.stream=true",
            "--set",
            f"frame_builder.photon_table_path={_folder(t, 'table.npz')}",
        ],
        "frame_builder.photon_table_path",
    ),
    (
        "run-photon-table-under-a-file",
        lambda t: [
            "run",
            good(t),
            "--out",
            str(t / "r"),
            "--set",
            "frame_builder.stream=true",
            "--set",
            f"frame_builder.photon_table_path={_file(t)}/photons.npz",
        ],
        "frame_builder.photon_table_path",
    ),
    (
        "sweep-out-foreign-folder",
        lambda t: ["sweep", good(t), "--out", _foreign_folder(t)],
        "--out",
    ),
    # sweeps whose rows would not say what ran (family 2), or too large (family 4)
    ("sweep-seed-axis", lambda t: _sweep(t, "--param", "seed=1,2"), "--seeds"),
    ("sweep-variant-sets-seed", lambda t: _sweep(t, "--variant", "a:seed=3"), "--seeds"),
    (
        "sweep-frames-axis-and-frames",
        lambda t: _sweep(t, "--param", "loop.frames=20,30", "--frames", "40"),
        "--frames",
    ),
    (
        "sweep-burn-in-axis-replaced",
        lambda t: _sweep(t, "--param", "loop.burn_in_frames=30,40", "--frames", "20"),
        "loop.burn_in_frames",
    ),
    (
        "sweep-duplicate-values",
        lambda t: _sweep(t, "--param", "photometry.magnitude=8,8.0"),
        "twice",
    ),
    (
        "sweep-too-many-points",
        lambda t: _sweep(
            t, "--param", "control.gain=0.1,0.2,0.3", "--seeds", "2", "--max-points", "5"
        ),
        "more than 5",
    ),
    (
        "sweep-dask-unreachable",
        lambda t: _sweep(t, "--scheduler", f"tcp://127.0.0.1:{_closed_port()}"),
        "--scheduler",
    ),
    # user errors that were internal errors (family 5)
    ("gains-damaged-modal-array", lambda t: ["gains", modal_run(t, "crc")], "true_modes_nm"),
    (
        "gains-modal-shapes-disagree",
        lambda t: ["gains", modal_run(t, "shape")],
        "measured_modes_nm",
    ),
    ("soapy-missing-section", lambda t: ["soapy", _soapy_without(t, "DM")], "DM"),
]
CASES += CASES_ISSUE_22


@pytest.fixture
def no_building(monkeypatch):
    """Fail the test if any case gets as far as building components."""
    import soapy_pwfs.assembly.build

    def refuse(*args, **kwargs):
        raise AssertionError("a bad input reached the build step")

    monkeypatch.setattr(soapy_pwfs.assembly.build, "build", refuse)
    monkeypatch.setattr("soapy_pwfs.loop.simulation.build", refuse)


@pytest.mark.slow
@pytest.mark.parametrize("name, make_argv, must_name", CASES, ids=[c[0] for c in CASES])
def test_every_bad_input_is_one_line_exit_2(
    name, make_argv, must_name, tmp_path, capsys, no_building
):
    argv = make_argv(tmp_path)
    status = cli.main(argv)
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.strip()]
    errors = [line for line in lines if "warning:" not in line]
    assert status == 2, err
    assert "Traceback" not in err
    assert len(errors) == 1, err
    assert errors[0].startswith("soapy_pwfs: ") and "error" in errors[0], err
    assert must_name in errors[0], err


def test_the_corpus_is_large_and_covers_every_command():
    assert len(CASES) >= 40
    seen = {name.split("-")[0] for name, _, _ in CASES}
    assert {"config", "set", "run", "sweep", "plot", "gains", "flux", "bench"} <= seen


def test_cache_folder_that_is_a_file_is_one_line(tmp_path, capsys, monkeypatch):
    path = tmp_path / "cachefile"
    path.write_text("x")
    monkeypatch.setenv("SOAPY_PWFS_CACHE", str(path))
    assert cli.main(["cache"]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "SOAPY_PWFS_CACHE" in err


def test_debug_shows_the_traceback(tmp_path):
    with pytest.raises(Exception, match="does not exist"):
        cli.main(["--debug", "info", str(tmp_path / "nope.yaml")])
    with pytest.raises(Exception, match="does not exist"):
        cli.main(["info", str(tmp_path / "nope.yaml"), "--debug"])


def test_an_internal_error_is_one_line_exit_1(tmp_path, capsys, monkeypatch):
    import soapy_pwfs.interfaces.info

    def broken(config):
        raise ZeroDivisionError("boom")

    monkeypatch.setattr(soapy_pwfs.interfaces.info, "derived_quantities", broken)
    assert cli.main(["info", good(tmp_path)]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "internal error: ZeroDivisionError: boom" in err[0]
    assert "--debug" in err[0]


def test_a_number_without_a_dot_is_a_number(tmp_path, capsys):
    """YAML 1.1 reads 1e-6 as text; on the command line and in files it is a float."""
    from soapy_pwfs.assembly import load_config

    assert cli.parse_overrides(["photometry.throughput=1e-6"]) == {"photometry.throughput": 1e-6}
    path = tmp_path / "e.yaml"
    path.write_text(yaml.safe_dump(small()) + "")
    cfg = load_config(path, {"photometry.throughput": "5e-1", "loop.frames": "2e2"})
    assert cfg.photometry.throughput == 0.5 and cfg.loop.frames == 200
    assert cli.main(["info", str(path), "--set", "photometry.throughput=1e-6", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["bands"][0]["photons_per_frame"] > 0


def test_stray_files_in_a_sweep_folder_are_reported_not_fatal(tmp_path):
    """A note or a torn file among the points is ignored (one warning), never a traceback."""
    from soapy_pwfs.experiments.sweep_resume import finished_points

    points = tmp_path / "points"
    points.mkdir()
    (points / "notes.txt").write_text("mine")
    (points / "0123456789ab.json").write_text("[1, 2]")
    (points / "abcdefabcdef.json").write_bytes(b"\xff\xfe")
    (points / "readme.json").write_text("{}")
    lines: list[str] = []
    assert finished_points(tmp_path, lines.append) == {}
    assert len(lines) == 4 and all("warning" in line for line in lines)


def test_a_read_only_output_folder_is_refused_before_building(tmp_path, capsys, no_building):
    import os
    import stat

    if os.geteuid() == 0:
        pytest.skip("root writes into read-only folders (the /proc case above covers it)")
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(stat.S_IRUSR | stat.S_IXUSR)
    try:
        assert cli.main(["run", good(tmp_path), "--out", str(locked / "run")]) == 2
    finally:
        locked.chmod(stat.S_IRWXU)
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--out" in err[0] and "cannot write" in err[0]


def test_an_error_line_never_embeds_a_huge_value(tmp_path, capsys):
    """A 0.2 kB file whose value expands to 10**4 items (within bounds): a short line."""
    text = f"name: {_alias_bomb(levels=4)}\n"
    assert len(text) < 300
    assert cli.main(["info", _write(tmp_path / "n.yaml", text)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("soapy_pwfs: error: name: must be a string")
    assert len(err[0]) < 200, len(err[0])


def test_debug_is_accepted_after_the_soapy_command(tmp_path):
    with pytest.raises(Exception, match="does not exist"):
        cli.main(["soapy", str(tmp_path / "nope.yaml"), "--debug"])


def test_a_key_given_twice_names_both_lines(tmp_path, capsys):
    text = "seed: 3\nloop:\n  frames: 30\n  frames: 40\n"
    assert cli.main(["info", _write(tmp_path / "d.yaml", text)]) == 2
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert "loop.frames" in line and "lines 3 and 4" in line


def test_no_error_line_carries_a_raw_control_character(tmp_path, capsys):
    """A key holding a terminal escape sequence is echoed escaped, never raw."""
    path = tmp_path / "esc.yaml"
    path.write_text('"wfs\\e]0;pwned\\a\\e[2J": {}\n')
    assert cli.main(["info", str(path)]) == 2
    err = capsys.readouterr().err
    assert "\x1b" not in err and "\x07" not in err and "\\x1b" in err


def test_cache_clear_has_a_help_line(capsys):
    assert cli.main(["cache", "--help"]) == 0
    out = capsys.readouterr().out
    assert "--clear" in out and "remove the package's own entries" in " ".join(out.split())


def test_gains_on_a_read_only_run_folder_asks_for_out(tmp_path, capsys, monkeypatch):
    """The run folder cannot be written (read-only archive): one line before any work
    naming --out, and --out elsewhere writes the figures there."""
    import soapy_pwfs.interfaces.preflight

    run = Path(modal_run(tmp_path, damage="none"))
    rng = np.random.default_rng(0)
    true = rng.normal(size=(30, 4))
    np.savez(
        run / "telemetry.npz",
        strehl=np.full(30, 0.5),
        residual_rms_nm=np.full(30, 100.0),
        true_modes_nm=true,
        measured_modes_nm=0.7 * true,
    )
    real = soapy_pwfs.interfaces.preflight.probe_writable

    def read_only(folder):
        if Path(folder) == run:
            raise OSError(30, "Read-only file system")
        return real(folder)

    monkeypatch.setattr(soapy_pwfs.interfaces.preflight, "probe_writable", read_only)
    assert cli.main(["gains", str(run), "--modes", "1"]) == 2
    err = capsys.readouterr().err
    assert "Read-only file system" in err and "--out" in err and len(err.splitlines()) == 1
    out = tmp_path / "elsewhere"
    assert cli.main(["gains", str(run), "--modes", "1", "--out", str(out)]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["optical_gains.csv", "optical_gains.png"]
    gains = np.loadtxt(out / "optical_gains.csv", delimiter=",", skiprows=1)[:, 1]
    np.testing.assert_allclose(gains, 0.7, rtol=1e-6)
