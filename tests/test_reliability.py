"""No lost or mislabelled results: cache integrity, staged run folders, zero flux.

Small configurations (16 px pupils, 40 modes, tens to a few hundred frames): seconds.
"""

from __future__ import annotations

import json
import logging
import warnings

import numpy as np
import pytest
import yaml

from soapy_pwfs import cli
from soapy_pwfs.assembly import config_from_dict
from soapy_pwfs.loop import Simulation
from soapy_pwfs.runtime.cache import DiskCache, atomic_writer, hash_inputs
from tests.helpers import small

# --- zero and near-zero flux -------------------------------------------------------------


def _residual_tail(magnitude, gain, frames=200, **sections):
    cfg = config_from_dict(
        small(
            photometry={"magnitude": magnitude},
            control={"scheme": sections.pop("scheme", "single"), "gain": gain},
            loop={"frames": frames, "burn_in_frames": 20},
            **sections,
        )
    )
    result = Simulation(cfg).run()
    return float(np.mean(result.residual_rms_nm[-50:])), result


@pytest.mark.parametrize(
    "sections",
    [
        {},
        {
            "scheme": "combined",
            "wfs": {
                "wavelengths_nm": [500.0, 1700.0],
                "detector_pupil_px": 16,
                "oversampling": 2,
                "modulation_arcsec": 0.3,
            },
        },
    ],
    ids=["single-band", "two-band-combined"],
)
def test_the_loop_holds_at_magnitude_35(sections):
    """No photon is detected: the slopes are 0 and the mirror stays flat, so the residual
    is the open-loop one (before this fix the reference slopes were subtracted from an
    empty frame and the mirror walked away: 367 -> 2761 nm in 200 frames)."""
    open_loop, _ = _residual_tail(35.0, 0.0, **json.loads(json.dumps(sections)))
    closed, result = _residual_tail(35.0, 0.5, **json.loads(json.dumps(sections)))
    assert result.empty_frames == 200
    assert closed <= 1.02 * open_loop
    bright, _ = _residual_tail(5.0, 0.5, **json.loads(json.dumps(sections)))
    assert bright < 0.5 * open_loop  # the same loop does correct when there is light


def test_empty_frames_give_zero_slopes_but_a_dim_frame_does_not():
    from soapy_pwfs.assembly.build import build

    comp = build(config_from_dict(small()))
    sensor = comp.sensor
    shape = sensor.reference_frames.shape
    assert np.all(sensor.slopes_from_frames(np.zeros(shape)) == 0)
    one = np.zeros(shape)
    one[
        0,
        sensor.optics.geometry.detector_start(1) + 5,
        sensor.optics.geometry.detector_start(1) + 5,
    ] = 1
    assert np.any(sensor.slopes_from_frames(one) != 0)


def test_zero_photons_gives_finite_control_and_summary(tmp_path):
    """photons_per_frame 0: calibration uses a unit source, nothing is NaN, a warning says
    the frames carry no signal, and the run still exits 0."""
    cfg = tmp_path / "dark.yaml"
    cfg.write_text(
        yaml.safe_dump(
            small(photometry={"photons_per_frame": [0.0]}, loop={"frames": 30, "burn_in_frames": 5})
        )
    )
    out = tmp_path / "run"
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        status = cli.main(["run", str(cfg), "--out", str(out), "--no-figures"])
    assert status == 0
    text = (out / "summary.json").read_text()
    assert "nan" not in text.lower()
    summary = json.loads(text)
    assert np.isfinite(summary["control"]["condition_number"])
    assert summary["empty_frames"] == 30


def test_low_flux_is_warned_before_the_run(tmp_path, capsys):
    cfg = tmp_path / "faint.yaml"
    cfg.write_text(yaml.safe_dump(small(photometry={"magnitude": 35.0})))
    assert cli.main(["info", str(cfg)]) == 0
    err = capsys.readouterr().err
    assert "warning: photometry:" in err and "holds its command" in err
    cfg.write_text(yaml.safe_dump(small(photometry={"magnitude": 5.0})))
    assert cli.main(["info", str(cfg)]) == 0
    assert "photometry" not in capsys.readouterr().err


# --- cache integrity ---------------------------------------------------------------------


INPUTS = {"n": 3}
KEY = hash_inputs(INPUTS)


def _entry(tmp_path):
    cache = DiskCache(tmp_path)
    arrays = {"interaction": np.arange(1.0, 13.0).reshape(4, 3)}
    cache.save("interaction", KEY, inputs=INPUTS, **arrays)
    return cache, cache.path("interaction", KEY), arrays


def _truncate(path):
    path.write_bytes(path.read_bytes()[:200])


def _flip(path):
    data = bytearray(path.read_bytes())
    # np.savez stores arrays uncompressed: flip one bit inside the matrix's own bytes.
    at = bytes(data).find(np.arange(1.0, 13.0).tobytes())
    assert at > 0
    data[at + 40] ^= 0x01
    path.write_bytes(bytes(data))


def _zeros(path):
    np.savez(path, interaction=np.zeros((4, 3)))


def _wrong_shape_same_record(path):
    DiskCache(path.parent).save("interaction", KEY, inputs=INPUTS, interaction=np.ones((3, 3)))


def _no_record(path):
    np.savez(path, interaction=np.ones((4, 3)))


def _zeros_with_record(path):
    DiskCache(path.parent).save("interaction", KEY, interaction=np.zeros((4, 3)))


def _inputs_not_matching_the_key(path):
    DiskCache(path.parent).save("interaction", KEY, inputs={"n": 4}, interaction=np.ones((4, 3)))


def _other_key(path):
    DiskCache(path.parent).save("interaction", "k2", interaction=np.ones((4, 3)))
    path.write_bytes(DiskCache(path.parent).path("interaction", "k2").read_bytes())


@pytest.mark.parametrize(
    "damage",
    [
        _truncate,
        _flip,
        _zeros,
        _wrong_shape_same_record,
        _no_record,
        _zeros_with_record,
        _other_key,
    ],
)
def test_a_damaged_cache_entry_is_discarded_with_one_warning(tmp_path, caplog, damage):
    cache, path, arrays = _entry(tmp_path)
    loaded = cache.load("interaction", KEY, shapes={"interaction": (4, 3)})
    assert np.array_equal(loaded["interaction"], arrays["interaction"])
    damage(path)
    with caplog.at_level(logging.WARNING, logger="soapy_pwfs.runtime.cache"):
        assert cache.load("interaction", KEY, shapes={"interaction": (4, 3)}) is None
    records = [r for r in caplog.records if r.name == "soapy_pwfs.runtime.cache"]
    assert len(records) == 1 and "\n" not in records[0].getMessage()
    assert f"interaction_{KEY}.npz" in records[0].getMessage()
    assert not path.exists()  # discarded, so the next run recomputes and rewrites it


def test_entry_stores_its_inputs(tmp_path):
    _, path, _ = _entry(tmp_path)
    with np.load(path) as data:
        meta = json.loads(str(data["__meta__"]))
    assert (
        meta["inputs"] == {"n": 3} and meta["kind"] == "interaction" and len(meta["checksum"]) == 64
    )


def test_a_damaged_cached_matrix_is_recomputed_by_the_build(tmp_path, caplog):
    from soapy_pwfs.assembly.build import build

    cfg = config_from_dict(small())
    first = build(cfg, cache_dir=tmp_path)
    (path,) = tmp_path.glob("interaction_*.npz")
    path.write_bytes(path.read_bytes()[:1000])
    with caplog.at_level(logging.WARNING):
        again = build(cfg, cache_dir=tmp_path)
    assert np.allclose(again.interaction, first.interaction)
    assert sum("discarding damaged cache entry" in r.getMessage() for r in caplog.records) == 1
    assert DiskCache(tmp_path).load("interaction", path.stem.split("_", 1)[1]) is not None


def test_a_failed_cache_write_leaves_no_temporary(tmp_path, monkeypatch, caplog):
    import soapy_pwfs.runtime.cache

    def full_disk(path, data):
        with atomic_writer(path) as handle:
            handle.write(data[:10])
            raise OSError(28, "No space left on device")

    monkeypatch.setattr(soapy_pwfs.runtime.cache, "atomic_write_bytes", full_disk)
    with caplog.at_level(logging.WARNING):
        DiskCache(tmp_path).save("kl", "x", modes=np.ones(5))
    assert list(tmp_path.iterdir()) == []
    assert "could not write cache file" in caplog.text


def test_atomic_writer_keeps_the_old_file_on_failure(tmp_path):
    target = tmp_path / "a.txt"
    target.write_text("old")
    with pytest.raises(KeyboardInterrupt), atomic_writer(target) as handle:
        handle.write(b"new and partial")
        raise KeyboardInterrupt
    assert target.read_text() == "old" and [p.name for p in tmp_path.iterdir()] == ["a.txt"]


# --- run folders -------------------------------------------------------------------------


def _run_cfg(tmp_path, frames=12):
    cfg = tmp_path / "small.yaml"
    cfg.write_text(yaml.safe_dump(small(loop={"frames": frames, "burn_in_frames": 2})))
    return str(cfg)


def test_a_failure_while_writing_leaves_nothing_that_looks_complete(tmp_path, monkeypatch, capsys):
    """Full disk while saving the telemetry: exit 3, no run folder and no staging folder;
    the same command then works."""
    import soapy_pwfs.interfaces.outputs

    cfg, out = _run_cfg(tmp_path), tmp_path / "run"
    real = np.savez_compressed

    def full_disk(path, **arrays):
        real(path, **arrays)
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(soapy_pwfs.interfaces.outputs.np, "savez_compressed", full_disk)
    assert cli.main(["run", cfg, "--out", str(out), "--no-figures"]) == 3
    err = capsys.readouterr().err
    assert "No space left on device" in err and str(out) in err and "Traceback" not in err
    rescued = json.loads(err.split("its summary: ", 1)[1].splitlines()[0])
    assert 0 < rescued["long_exposure_strehl"] <= 1 and rescued["out"] == str(out)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["small.yaml"]
    monkeypatch.setattr(soapy_pwfs.interfaces.outputs.np, "savez_compressed", real)
    assert cli.main(["run", cfg, "--out", str(out), "--no-figures"]) == 0
    assert (out / "summary.json").exists()


def test_a_rerun_replaces_the_run_folder_whole(tmp_path):
    """Old figures do not survive a --no-figures rerun, nor an old summary new telemetry."""
    cfg, out = _run_cfg(tmp_path), tmp_path / "run"
    assert cli.main(["run", cfg, "--out", str(out), "--seed", "1"]) == 0
    assert (out / "strehl_vs_time.png").exists()
    (out / "notes-from-last-time.txt").write_text("x")
    assert cli.main(["run", cfg, "--out", str(out), "--seed", "2", "--no-figures"]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["config.yaml", "summary.json", "telemetry.npz"]
    assert json.loads((out / "summary.json").read_text())["seed"] == 2
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run", "small.yaml"]


def test_a_disk_too_full_for_the_run_folder_is_refused_before_set_up(tmp_path, monkeypatch, capsys):
    """The free space is checked against the run folder's size before anything runs."""
    import collections

    import soapy_pwfs.interfaces.outputs
    import soapy_pwfs.loop

    usage = collections.namedtuple("usage", "total used free")
    monkeypatch.setattr(
        soapy_pwfs.interfaces.outputs.shutil,
        "disk_usage",
        lambda path: usage(2**30, 2**30 - 2**20, 2**20),
    )

    def no_set_up(*args, **kwargs):
        raise AssertionError("the simulation was built before the disk check")

    monkeypatch.setattr(soapy_pwfs.loop.Simulation, "__init__", no_set_up)
    cfg, out = _run_cfg(tmp_path), tmp_path / "run"
    assert cli.main(["run", cfg, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "--out" in err and "1 MiB free" in err and "save_modal_telemetry" in err


def test_the_run_folder_size_estimate_bounds_the_written_folder(tmp_path):
    """An upper bound, and not a loose one: the telemetry arrays are most of it."""
    from soapy_pwfs.assembly import load_config
    from soapy_pwfs.interfaces.outputs import RUN_FOLDER_FIXED_BYTES, run_folder_bytes

    cfg, out = _run_cfg(tmp_path, frames=60), tmp_path / "run"
    assert cli.main(["run", cfg, "--out", str(out), "--seed", "1"]) == 0
    written = sum(p.stat().st_size for p in out.iterdir())
    estimate = run_folder_bytes(load_config(cfg))
    assert written <= estimate
    telemetry = (out / "telemetry.npz").stat().st_size
    arrays_estimate = estimate - RUN_FOLDER_FIXED_BYTES
    assert 0.5 * arrays_estimate <= telemetry <= arrays_estimate


def test_a_killed_writer_leaves_its_staging_folder_cleaned_next_time(tmp_path):
    from soapy_pwfs.interfaces.outputs import check_run_folder

    dead = tmp_path / ".run.999999999.abcd.partial"
    dead.mkdir()
    (dead / "telemetry.npz").write_text("half")
    check_run_folder(tmp_path / "run")
    assert not dead.exists()


def test_run_stopped_before_burn_in_reports_null_with_a_reason():
    from soapy_pwfs.loop import LoopResult

    result = LoopResult(
        strehl=np.full(3, 0.4),
        residual_rms_nm=np.full(3, 120.0),
        long_exposure_strehl=float("nan"),
        long_exposure_psf=np.zeros((4, 4)),
        true_modes_nm=None,
        measured_modes_nm=None,
        seconds_per_frame=0.01,
        last_frames=np.zeros((1, 4, 4)),
        interrupted=True,
    )
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        summary = result.summary(burn_in=10)
    assert summary["long_exposure_strehl"] is None and summary["residual_rms_nm_mean"] is None
    assert "before the end of the 10-frame burn-in" in summary["note"]
    assert summary["residual_rms_nm_last100"] == 120.0


def test_a_run_stopped_during_burn_in_exits_130_with_null_statistics(tmp_path, monkeypatch, capsys):
    """Ctrl-C at frame 3 of a 5-frame burn-in: the 3 frames are written (figures too),
    the statistics are null with the reason, no NaN and no RuntimeWarning."""
    from soapy_pwfs.control import integrator

    real = integrator.Integrator.step
    calls = {"n": 0}

    def interrupt(self, estimate):
        calls["n"] += 1
        if calls["n"] == 4:
            raise KeyboardInterrupt
        return real(self, estimate)

    monkeypatch.setattr(integrator.Integrator, "step", interrupt)
    cfg = tmp_path / "c.yaml"
    cfg.write_text(yaml.safe_dump(small(loop={"frames": 50, "burn_in_frames": 5})))
    out = tmp_path / "run"
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        status = cli.main(["run", str(cfg), "--out", str(out)])
    assert status == 130
    text = (out / "summary.json").read_text()
    summary = json.loads(text)
    assert "nan" not in text.lower()
    assert summary["interrupted"] is True and summary["frames"] == 4
    assert summary["long_exposure_strehl"] is None and "burn-in" in summary["note"]
    assert (out / "strehl_vs_time.png").exists()
    assert "n/a" in capsys.readouterr().out


def test_a_failed_wisdom_write_leaves_no_temporary(tmp_path, monkeypatch):
    import os

    import soapy_pwfs.runtime.cache
    from soapy_pwfs.optics.fft import HAVE_PYFFTW, FFTBackend
    from soapy_pwfs.runtime.cache import WisdomFile

    if not HAVE_PYFFTW:
        pytest.skip("no pyfftw")
    real_fdopen = os.fdopen

    class FullDisk:
        def __init__(self, handle):
            self.handle = handle

        def __enter__(self):
            return self

        def __exit__(self, *exc):
            self.handle.close()

        def write(self, data):
            self.handle.write(data[:5])
            raise OSError(28, "No space left on device")

    monkeypatch.setattr(soapy_pwfs.runtime.cache.os, "fdopen", lambda *a: FullDisk(real_fdopen(*a)))
    # measure: estimate plans never touch wisdom (they must not depend on it)
    backend = FFTBackend(threads=1, planner="measure", wisdom=WisdomFile(tmp_path / "w.bin"))
    backend.plan((1, 8, 8), forward=True)  # plans, then tries to save the wisdom
    assert list(tmp_path.iterdir()) == []


def test_wisdom_round_trips_through_its_file(tmp_path):
    from soapy_pwfs.optics import fft
    from soapy_pwfs.runtime.cache import WisdomFile

    if not fft.HAVE_PYFFTW:
        pytest.skip("no pyfftw")
    store = WisdomFile(tmp_path / "w.bin")
    fft.FFTBackend(threads=1, planner="measure", wisdom=store).plan((1, 12, 12), forward=True)
    saved = store.read()
    assert saved == fft.export_wisdom() and b"(fftw" in saved
    assert fft.import_wisdom(saved)


def test_damaged_wisdom_is_ignored(tmp_path):
    from soapy_pwfs.optics.fft import HAVE_PYFFTW, FFTBackend, import_wisdom
    from soapy_pwfs.runtime.cache import WisdomFile

    if not HAVE_PYFFTW:
        pytest.skip("no pyfftw")
    (tmp_path / "w.bin").write_bytes(b"\x80\x04garbage")
    assert not import_wisdom(b"\x80\x04garbage")
    backend = FFTBackend(threads=1, planner="measure", wisdom=WisdomFile(tmp_path / "w.bin"))
    plan = backend.plan((1, 8, 8), forward=True)
    plan.buffer[...] = 1
    plan.execute()
    assert abs(plan.buffer[0, 0, 0] - 64) < 1e-4


def test_the_exit_codes_are_documented():
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    for doc in ("README.md", "docs/reliability.md"):
        text = (root / doc).read_text()
        for code in (
            cli.EXIT_OK,
            cli.EXIT_INTERNAL,
            cli.EXIT_USAGE,
            cli.EXIT_OUTPUT,
            cli.EXIT_SIGINT,
            cli.EXIT_SIGTERM,
        ):
            assert f"| {code} |" in text, (doc, code)


def test_plot_accepts_a_run_stopped_during_burn_in(tmp_path):
    """Its summary has null statistics; the comparison figure still draws its frames."""
    run = tmp_path / "cut"
    run.mkdir()
    np.savez(run / "telemetry.npz", strehl=np.full(3, 0.3), residual_rms_nm=np.full(3, 200.0))
    (run / "summary.json").write_text(json.dumps({"long_exposure_strehl": None}))
    assert cli.main(["plot", str(run), "--out", str(tmp_path / "c.png")]) == 0
    assert (tmp_path / "c.png").stat().st_size > 0


@pytest.mark.parametrize("command", ["run", "calibrate"])
def test_an_unwritable_cache_degrades_to_no_cache(tmp_path, monkeypatch, caplog, command):
    """SOAPY_PWFS_CACHE naming a file (or a folder that cannot be written): the command
    does its work and exits 0, with one warning naming the variable to change."""
    import soapy_pwfs.runtime.cache

    blocker = tmp_path / "not-a-folder"
    blocker.write_text("x")
    monkeypatch.setenv("SOAPY_PWFS_CACHE", str(blocker))
    monkeypatch.setattr(soapy_pwfs.runtime.cache, "_unusable_roots_warned", set(), raising=False)
    cfg, out = _run_cfg(tmp_path), tmp_path / "run"
    args = [command, cfg] + (["--out", str(out), "--no-figures"] if command == "run" else [])
    with caplog.at_level(logging.WARNING, logger="soapy_pwfs.runtime.cache"):
        assert cli.main(args) == 0
    warnings_seen = [r.getMessage() for r in caplog.records if r.name == "soapy_pwfs.runtime.cache"]
    assert len(warnings_seen) == 1 and "SOAPY_PWFS_CACHE" in warnings_seen[0], warnings_seen
    assert blocker.read_text() == "x"
    if command == "run":
        assert json.loads((out / "summary.json").read_text())["frames"] == 12
