"""Members from a package outside soapy_pwfs, found through entry points.

``tests/out_of_tree/toy_members`` is a third-party package: a phase-contrast wavefront
sensor, a photon counter that declares ``PhotonCounter`` and a Tikhonov reconstructor,
one file each, declared under the ``soapy_pwfs.members`` entry-point group. Each test
installs it as pip would leave it (the package and a ``.dist-info`` with its
``entry_points.txt`` on a path entry) and runs, in a fresh interpreter, what a user
would: ``soapy_pwfs run``, the photon stream, the Soapy plug-in. Nothing in soapy_pwfs
names the members.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from soapy_pwfs.config.registry import BUILTIN_MEMBERS, ENTRY_POINT_GROUP, member_entry_points
from tests.helpers import small

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = Path(__file__).resolve().parent / "out_of_tree" / "toy_members"
ENTRY_POINTS = {
    "oot_wfs": "toy_members.wfs",
    "oot_detector": "toy_members.detector",
    "oot_reconstructor": "toy_members.reconstructor",
}


def install(site: Path, entry_points: dict[str, str] = ENTRY_POINTS) -> dict[str, str]:
    """The toy package on path entry ``site``, as an installed distribution; the
    environment a subprocess needs to see it."""
    shutil.copytree(PACKAGE, site / "toy_members")
    info = site / "toy_members-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: toy-members\nVersion: 0.1\n")
    lines = [f"[{ENTRY_POINT_GROUP}]"] + [f"{k} = {v}" for k, v in entry_points.items()]
    (info / "entry_points.txt").write_text("\n".join(lines) + "\n")
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(site), str(ROOT)])
    env["SOAPY_PWFS_CACHE"] = str(site / "cache")
    return env


def run_cli(env: dict, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "soapy_pwfs", *args],
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
        cwd=ROOT,
    )


def summary(out: Path) -> dict:
    return json.loads((out / "summary.json").read_text())


def write(path: Path, data: dict) -> Path:
    path.write_text(yaml.safe_dump(data))
    return path


def test_the_shipped_members_are_declared_as_entry_points():
    """pyproject.toml declares every module of BUILTIN_MEMBERS under the group, and
    nothing else of the package (the two lists are one truth)."""
    ours = {ep.value for ep in member_entry_points() if ep.value.startswith("soapy_pwfs.")}
    assert ours == set(BUILTIN_MEMBERS)


def test_an_out_of_tree_sensor_and_reconstructor_close_the_loop_in_run(tmp_path):
    env = install(tmp_path / "site")
    sensor = {
        "atmosphere": {"r0_500nm_m": 0.2},
        "wfs": {"type": "oot_phase_contrast", "wavelengths_nm": [2200.0], "pixels_across": 24},
        "dm": {"n_modes": 20},
        "photometry": {"photons_per_frame": [2e5]},
        "control": {
            "scheme": None,
            "band_reduction": "single",
            "reconstructor": "oot_tikhonov",
            "gain": 0.5,
        },
        "loop": {"frames": 120, "burn_in_frames": 40},
        "numerics": {"fft_planner": "estimate"},
    }
    toy_sensor = {**small(**sensor), "wfs": sensor["wfs"]}  # no pyramid keys
    closed = write(tmp_path / "closed.yaml", toy_sensor)
    done = run_cli(env, "run", str(closed), "--no-figures", "--out", str(tmp_path / "closed"))
    assert done.returncode == 0, done.stderr
    opened = dict(toy_sensor)
    opened["control"] = {**opened["control"], "gain": 0.0}
    done = run_cli(
        env, "run", str(write(tmp_path / "open.yaml", opened)), "--no-figures",
        "--out", str(tmp_path / "open"),
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    s_closed, s_open = summary(tmp_path / "closed"), summary(tmp_path / "open")
    assert s_closed["scheme"] == "single+oot_tikhonov"
    # the toy reconstructor's control matrix corrects: the residual falls well below
    # the open loop's (the same atmosphere: same seed)
    assert s_closed["residual_rms_nm_mean"] < 0.6 * s_open["residual_rms_nm_mean"]
    assert s_closed["long_exposure_strehl"] > s_open["long_exposure_strehl"] + 0.1


def test_an_out_of_tree_photon_counter_runs_the_photon_stream(tmp_path):
    """The photon stream asks the detector's capability, not its name: the toy counter
    streams, and its frames hold gate x photons (Poisson) as the frame model's do."""
    env = install(tmp_path / "site")
    photons = 4e4
    data = small(
        detector={"type": "oot_counter", "gate_efficiency": 0.5},
        photometry={"photons_per_frame": [photons]},
        frame_builder={"type": "fixed_exposure", "stream": True, "n_substeps": 4},
        loop={"frames": 60, "burn_in_frames": 20},
        numerics={"fft_planner": "estimate"},
        output={"save_modal_telemetry": False},
    )
    out = tmp_path / "stream"
    done = run_cli(
        env, "run", str(write(tmp_path / "s.yaml", data)), "--no-figures", "--out", str(out)
    )
    assert done.returncode == 0, done.stderr
    stream = summary(out)["stream"]
    assert stream["frames_built"] == 60 and stream["dead_time_loss_fraction"] == 0.0
    detected = stream["mean_photons_per_frame"]
    # the pupil images hold nearly all the band's light (a few % leave the field)
    assert 0.85 * 0.5 * photons < detected <= 0.5 * photons * 1.001
    # and the same counter without the stream: the frame model's counts agree
    data["frame_builder"] = {"type": "fixed_exposure", "stream": False}
    frames_out = tmp_path / "frames"
    done = run_cli(
        env, "run", str(write(tmp_path / "f.yaml", data)), "--no-figures", "--out", str(frames_out)
    )
    assert done.returncode == 0, done.stderr
    assert summary(frames_out)["long_exposure_strehl"] == pytest.approx(
        summary(out)["long_exposure_strehl"], abs=0.05
    )


def test_a_detector_that_does_not_stream_is_refused_by_its_capability(tmp_path):
    env = install(tmp_path / "site")
    data = small(detector={"type": "ccd"}, control={"scheme": "summed"},
                 frame_builder={"type": "fixed_exposure", "stream": True})  # fmt: skip
    done = run_cli(env, "info", str(write(tmp_path / "c.yaml", data)))
    assert done.returncode == 2
    assert "detector.type" in done.stderr and "dates each photon" in done.stderr


SOAPY_SCRIPT = """
import json, sys
import numpy as np
from soapy_pwfs import soapy_plugin
conf = sys.argv[1]
quick = {"pupilSize": 32, "nIters": 60, "Telescope.telDiam": 2.0, "Telescope.obsDiam": 0.28,
         "WFS.0.nxSubaps": 16, "WFS.0.amplitude_modulation": 0.3, "DM.0.nxActuators": 30,
         "Science.0.pxls": 64, "verbosity": 0, **json.loads(sys.argv[2])}
soapy_plugin.register()
sim = soapy_plugin.load_sim(conf, quick)
sim.aoinit()
sim.makeIMat(forceNew=True)
sim.aoloop()
wfs = sim.wfss[0]
print(json.dumps({
    "class": type(wfs).__name__, "wfs": wfs.plan.config.wfs.type,
    "detector": wfs.plan.config.detector.type,
    "gate": getattr(wfs.plan.config.detector, "gate_efficiency", None),
    "recon": type(sim.recon).__name__,
    "strehl": float(np.asarray(sim.longStrehl)[0, -1]),
}))
"""


@pytest.mark.slow
def test_out_of_tree_members_run_inside_soapy(tmp_path):
    """The plug-in walks the registered members: the toy sensor is a Soapy WFS type, the
    toy counter's ``gate_efficiency`` a Soapy WFS key, the toy reconstructor a Soapy
    reconstructor type, with no edit of the plug-in."""
    pytest.importorskip("soapy")
    env = install(tmp_path / "site")
    script = tmp_path / "soapy_run.py"
    script.write_text(SOAPY_SCRIPT)
    conf = ROOT / "conf" / "soapy" / "mkid_pwfs.yaml"
    overrides = {
        "WFS.0.type": "OotPhaseContrast",
        "WFS.0.detector": "oot_counter",
        "WFS.0.gate_efficiency": 0.5,
        "Reconstructor.type": "PwfsOotTikhonov",
    }
    done = subprocess.run(
        [sys.executable, str(script), str(conf), json.dumps(overrides)],
        env=env, capture_output=True, text=True, timeout=600, cwd=tmp_path,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr[-3000:]
    got = json.loads(done.stdout.strip().splitlines()[-1])
    assert got["class"] == "OotPhaseContrast" and got["wfs"] == "oot_phase_contrast"
    assert got["detector"] == "oot_counter" and got["gate"] == 0.5
    assert got["recon"] == "PwfsOotTikhonov"
    assert got["strehl"] > 0.3  # the loop closed on the toy sensor (open: a few %)


def test_a_broken_entry_point_is_named_when_its_member_is_asked_for(tmp_path):
    """A third-party module that fails to import does not stop runs that do not need it;
    a configuration that names a missing member is told which entry point failed."""
    env = install(tmp_path / "site", {**ENTRY_POINTS, "broken": "toy_members.no_such_module"})
    ok = small(loop={"frames": 5, "burn_in_frames": 1}, numerics={"fft_planner": "estimate"})
    done = run_cli(env, "info", str(write(tmp_path / "ok.yaml", ok)))
    assert done.returncode == 0, done.stderr
    bad = small(wfs={"type": "broken_sensor"})
    done = run_cli(env, "info", str(write(tmp_path / "bad.yaml", bad)))
    assert done.returncode == 2
    assert "wfs.type" in done.stderr and "broken (toy_members.no_such_module" in done.stderr


@pytest.mark.slow
def test_a_key_of_another_detector_type_is_refused_in_soapy(tmp_path):
    """``dead_time_us: 10`` with ``detector: CCD`` names the key (at its MKID default it
    is harmless, as in soapy_pwfs's own YAML)."""
    sp = pytest.importorskip("soapy_pwfs.soapy_plugin")
    conf = ROOT / "conf" / "soapy" / "mkid_pwfs.yaml"
    quick = {"pupilSize": 32, "Telescope.telDiam": 2.0, "WFS.0.nxSubaps": 16,
             "DM.0.nxActuators": 10, "verbosity": 0, "WFS.0.detector": "CCD",
             "WFS.0.scheme": "summed"}  # fmt: skip
    sp.register()
    try:
        sim = sp.load_sim(conf, {**quick, "WFS.0.dead_time_us": 10.0})
        with pytest.raises(sp.SoapyPluginError) as info:
            sim.aoinit()
        assert info.value.key == "WFS.0.dead_time_us" and "mkid" in info.value.reason
        sim = sp.load_sim(conf, {**quick, "WFS.0.dead_time_us": 0.0})
        sim.aoinit()
        assert sim.wfss[0].plan.config.detector.type == "ccd"
    finally:
        sp.unregister()
