"""Plumbing of issue 7c: the on-disk state module, the sensor's one call per frame,
the side threads of the loop (bit-identical to a serial loop), the layering."""

from __future__ import annotations

import ast
import pathlib

import numpy as np
import pytest

import soapy_pwfs.loop.modal_telemetry
from soapy_pwfs.assembly import config_from_dict
from soapy_pwfs.loop import Simulation
from soapy_pwfs.optics.geometry import circular_pupil
from soapy_pwfs.physics.science import ScienceCamera
from soapy_pwfs.runtime import cache
from tests.helpers import small

ROOT = pathlib.Path(__file__).resolve().parents[1] / "soapy_pwfs"
#: Calls and modules that read or write files.
FILE_IO_CALLS = {"open", "read_bytes", "write_bytes", "read_text", "write_text", "replace"}
FILE_IO_MODULES = {"pathlib", "pickle", "shutil", "tempfile"}


def _modules(folder: str):
    for path in sorted((ROOT / folder).rglob("*.py")):
        yield path, ast.parse(path.read_text())


@pytest.mark.parametrize("folder", ["optics", "detectors"])
def test_kernels_import_nothing_from_the_package_above(folder):
    # errors and compiled (numba's decorator with its cache fallback) are leaves: they
    # import nothing of the package (checked below)
    allowed = {f"soapy_pwfs.{folder}", "soapy_pwfs.errors", "soapy_pwfs.runtime.compiled"}
    offenders = []
    for path, tree in _modules(folder):
        for node in ast.walk(tree):
            names = []
            if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                names = [node.module]
            elif isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            for name in names:
                if name.startswith("soapy_pwfs") and not any(
                    name == a or name.startswith(a + ".") for a in allowed
                ):
                    offenders.append(f"{path.name}:{node.lineno} {name}")
    assert not offenders, offenders


def _package_imports(path: pathlib.Path) -> list[str]:
    tree = ast.parse(path.read_text())
    names = [
        n.module if isinstance(n, ast.ImportFrom) else a.name
        for n in ast.walk(tree)
        if isinstance(n, ast.Import | ast.ImportFrom)
        for a in (n.names if isinstance(n, ast.Import) else [None])
    ]
    return [m for m in names if m and m.startswith("soapy_pwfs")]


def test_the_ground_floor_imports_nothing_above_it():
    """errors.py imports nothing of the package; runtime/ (the cache, the compiled
    kernels' switch, threads, stop requests, telemetry) only errors and itself
    (docs/design.md, section 1)."""
    assert not _package_imports(ROOT / "errors.py")
    modules = sorted((ROOT / "runtime").glob("*.py"))
    assert {m.name for m in modules} >= {"cache.py", "compiled.py", "threads.py"}
    above = {
        m.name: [i for i in _package_imports(m)
                 if i != "soapy_pwfs.errors" and not i.startswith("soapy_pwfs.runtime")]
        for m in modules
    }  # fmt: skip
    assert not any(above.values()), above


def test_optics_reads_and_writes_no_files():
    """FFT wisdom crosses into optics as bytes; the files are soapy_pwfs.runtime.cache's."""
    offenders = []
    for path, tree in _modules("optics"):
        for node in ast.walk(tree):
            if isinstance(node, ast.Import | ast.ImportFrom):
                names = [node.module] if isinstance(node, ast.ImportFrom) else []
                names += [a.name for a in node.names]
                offenders += [f"{path.name}: import {n}" for n in names if n in FILE_IO_MODULES]
            if isinstance(node, ast.Call):
                func = node.func
                name = func.attr if isinstance(func, ast.Attribute) else getattr(func, "id", "")
                # str.replace is text, not a file: only attribute calls on a path count,
                # and optics has no path objects left, so any of these names is suspect.
                if name in FILE_IO_CALLS - {"replace"}:
                    offenders.append(f"{path.name}:{node.lineno} {name}()")
    assert not offenders, offenders


def test_default_cache_dir_follows_the_environment(monkeypatch, tmp_path):
    monkeypatch.setenv("SOAPY_PWFS_CACHE", str(tmp_path / "c"))
    assert cache.default_cache_dir() == tmp_path / "c"
    assert cache.WisdomFile.default("single").path == tmp_path / "c" / "fftw_wisdom_single.bin"
    monkeypatch.delenv("SOAPY_PWFS_CACHE")
    assert cache.default_cache_dir() == pathlib.Path.home() / ".cache" / "soapy_pwfs"


def test_a_staging_folder_is_published_whole_or_not_at_all(tmp_path):
    target = tmp_path / "run"
    target.mkdir()
    (target / "old.txt").write_text("old")
    with pytest.raises(RuntimeError), cache.staging_folder(target) as staging:
        (staging / "new.txt").write_text("half")
        raise RuntimeError("killed while writing")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]
    assert sorted(p.name for p in target.iterdir()) == ["old.txt"]
    with cache.staging_folder(target) as staging:
        (staging / "new.txt").write_text("new")
        cache.publish_folder(staging, target)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]
    assert sorted(p.name for p in target.iterdir()) == ["new.txt"]


def test_probe_writable_leaves_nothing_behind(tmp_path):
    cache.probe_writable(tmp_path / "a" / "b")
    assert (tmp_path / "a" / "b").is_dir() and not any((tmp_path / "a" / "b").iterdir())
    (tmp_path / "file").write_text("x")
    with pytest.raises(OSError):
        cache.probe_writable(tmp_path / "file" / "below")


def test_measure_is_optics_then_hook_then_detector():
    sim = Simulation(config_from_dict(small()))
    sensor = sim.components.sensor
    events = []
    optics, detector = sensor.optics.intensity, sensor.detector.detect
    sensor.optics.intensity = lambda opd: events.append("optics") or optics(opd)
    sensor.detector.detect = lambda p, rng: events.append("detector") or detector(p, rng)
    opd = sim.components.atmosphere.opd_nm()
    frames, slopes = sensor.measure(opd, np.random.default_rng(4), lambda: events.append("hook"))
    assert events == ["optics", "hook", "detector"]
    ref_frames, ref_slopes = sensor.detect(sensor.photons(opd), np.random.default_rng(4))
    assert np.array_equal(frames, ref_frames) and np.array_equal(slopes, ref_slopes)


def _serial_loop(c, cfg, n_frames, seed):
    """The loop of docs/DESIGN, one step after the other on one thread."""
    from soapy_pwfs.assembly.calibration import band_control_matrices
    from soapy_pwfs.control.integrator import Integrator

    rng = np.random.default_rng([seed, 2])
    integrator = Integrator(
        c.dm.n_modes, cfg.control.gain, cfg.control.delay_frames, cfg.control.leak
    )
    cm = c.control.matrix.astype(np.float32)
    bands = band_control_matrices(c)
    c.science.reset()
    truth, measured, per_band = [], [], []
    commands = integrator.commands
    for _ in range(n_frames):
        residual = c.atmosphere.opd_nm() - c.dm.opd_nm(commands)
        _, slopes = c.sensor.detect(c.sensor.photons(residual), rng)
        c.science.record(residual)
        truth.append(c.dm.project(residual))
        estimate = cm @ slopes.astype(np.float32)
        measured.append(estimate)
        per_band.append([m @ slopes[r].astype(np.float32) for r, m in bands])
        commands = integrator.step(estimate)
        c.atmosphere.step()
    return np.array(truth, np.float32), np.array(measured, np.float32), np.array(per_band)


@pytest.mark.parametrize("block", [1, 5])
def test_the_threaded_loop_is_bit_identical_to_a_serial_loop(tmp_path, monkeypatch, block):
    """Side threads (science, atmosphere, telemetry) change when work runs, not what.

    The one exception is the true-mode telemetry projected in blocks of frames (5: 12
    frames cross two blocks and end in a partial one): float32 rounding only.
    """
    monkeypatch.setattr(soapy_pwfs.loop.modal_telemetry, "TRUE_MODE_BLOCK_FRAMES", block)
    raw = small(
        wfs={"wavelengths_nm": [700.0, 1700.0], "bandwidths_nm": [70.0, 170.0]},
        control={"scheme": "combined"},
        output={"save_modal_telemetry": True},
    )
    cfg = config_from_dict(raw)
    threaded = Simulation(cfg, cache_dir=tmp_path).run(frames=12, seed=3)
    serial = Simulation(cfg, cache_dir=tmp_path)
    truth, measured, per_band = _serial_loop(serial.components, cfg, 12, 3)
    science = serial.components.science
    assert np.array_equal(threaded.strehl, science.strehl_history)
    assert np.array_equal(threaded.residual_rms_nm, science.rms_history)
    assert np.array_equal(threaded.long_exposure_psf, science.long_exposure_psf)
    if block == 1:
        assert np.array_equal(threaded.true_modes_nm, truth)
    scale = np.abs(truth).max()
    assert scale > 0 and np.abs(threaded.true_modes_nm - truth).max() <= 1e-5 * scale
    assert np.array_equal(threaded.measured_modes_nm, measured)
    assert threaded.band_measured_modes_nm.shape == (12, 2, 40)
    assert np.array_equal(threaded.band_measured_modes_nm, per_band)


def test_the_long_exposure_is_the_mean_of_the_centred_psfs():
    pupil = circular_pupil(24, 0.14)
    camera = ScienceCamera(pupil, 1650.0, 4, burn_in_frames=1)
    rng = np.random.default_rng(0)
    opds = [200.0 * rng.standard_normal(pupil.shape) for _ in range(4)]
    total = np.zeros_like(camera.perfect_psf)
    for i, opd in enumerate(opds):
        psf = camera.psf(opd)
        assert camera.record(opd) == psf.max() / camera.perfect_psf.max()
        if i >= 1:
            total += psf
    assert np.array_equal(camera.long_exposure_sum, total)
    peak = np.unravel_index(np.argmax(camera.long_exposure_psf), total.shape)
    assert abs(peak[0] - total.shape[0] // 2) <= 2 and abs(peak[1] - total.shape[1] // 2) <= 2


def test_a_figure_that_fails_to_save_leaves_no_file(tmp_path):
    import matplotlib.pyplot as plt

    from soapy_pwfs.analysis.figures import save_and_close

    fig, ax = plt.subplots()
    ax.plot([0, 1], [0, 1])
    save_and_close(fig, tmp_path / "ok.png")
    assert (tmp_path / "ok.png").read_bytes()[:4] == b"\x89PNG"
    fig, ax = plt.subplots()
    ax.set_title("$\\frac{$")  # mathtext that cannot be parsed: savefig raises
    with pytest.raises(ValueError):
        save_and_close(fig, tmp_path / "bad.png")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ok.png"]
